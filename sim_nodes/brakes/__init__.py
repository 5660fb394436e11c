"""Air brakes and ABS: brake-torque fits, pneumatics (treadle valve, delays, modulators, chambers),
the 4s/4m tractor and 2s/2m trailer ABS, the brake system that ties them, and a straight stop."""
