"""The observer-side ROS 2 nodes (thin shells over the ROS-free core) and their shared plumbing."""
