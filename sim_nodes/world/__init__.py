"""Everything around the truck: the road and its friction, the lane-following driver, the sensors."""
