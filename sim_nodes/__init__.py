"""sim_nodes: the simulated truck (plant, air brakes, ABS, driver, road, sensors) and its ROS nodes."""
