"""Air brakes and ABS: brake-torque fits, pneumatics (treadle valve, delays, modulators, chambers),
the 4s/4m tractor and 2s/2m trailer ABS, their configuration, the brake system that ties them, a
straight stop and the stop matrix of docs/brakes.md."""
