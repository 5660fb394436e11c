"""The simulator's ROS 2 nodes: ``truck_plant`` and ``brake_controller``."""
