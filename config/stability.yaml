description: >-
  Stability controller (jackknife_ros.mitigation, the stability_controller node): when it releases or
  limits an axle group's brakes and when it hands them back to the driver. Slips are |kappa| fractions of
  the reference speed (second-fastest wheel, accelerometer-integrated under braking). The values were
  chosen on the brake-in-turn matrix and the mitigation study's training runs (docs/mitigation.md).

# A group is "braking" once the driver asks for more than this (below push-out, ~48 kPa, no torque).
braking_pressure_kpa: 14.0
# The driver's demand arrives as a pedal fraction (EBC1 SPN 521); a full pedal asks for the reservoir.
full_pedal_pressure_kpa: 758.4
# Below this the rig is nearly stopped: every group goes back to the driver. An ABS cuts out near
# 2-3 m/s; handing locked tractor wheels back at 5 m/s still let the tractor yaw in by 15-20 deg
# while it stopped (stable failed-ABS training runs made near-jackknife).
min_speed: 2.5
# A working ABS never lets a wheel stay beyond lock_slip this long; a failed one does.
lock_time: 0.06
arm_time: 0.06
# The steer axle is eased (a failed-ABS front lock released) only while the drive tandem's worst wheel
# slips less than this. Front lateral force with a sliding rear spins the tractor, and a rear near its
# tire's peak (the drive's target slip, 8 %) has little lateral force to spare. Chosen on the matrix and
# 160 training runs: at the drive's arm slip (0.15) 50/85 training and 15/18 matrix runs were saved;
# 0.08: 63 and 17; 0.06: 67 and 17; 0.04: 67 and 18; 0.02: 65 and 18; 0.30: 34 and 13.
steer_ease_drive_slip: 0.04
recovered_slip: 0.06
recovered_time: 0.03
limit_initial: 0.3
# The cause's group, while the hitch state is not yet back in the safe region, brakes more only while
# it slips less than this (0: its limit does not rise): well below the tire's peak it keeps nearly all
# of its lateral force (friction ellipse), and held at a fixed low limit it gave away stopping distance.
held_slip: 0.03
# A warning naming a group's instability limits that group (ABS failed) before its wheels slip
# (1: wait for the slip).
warning_limit: 1.0
limit_exit_time: 0.6
# Divergence from the articulation the steer asks for (linear model's steady state), and the safe
# region inside it: the gap between the two is the hysteresis of the intervention's end.
divergence_angle_deg: 4.0
divergence_rate_deg_s: 6.0
safe_angle_deg: 3.0
safe_rate_deg_s: 3.0
# While the observer says its hitch estimate is unsupported, the measured yaw rate against the steady
# one stands in for the hitch state (and a frozen warning is not taken as a divergence).
safe_yaw_rate_error_deg_s: 3.0
safe_time: 0.5
frame_period: 0.02
# Answering a tractor instability with the trailer ABS working, the XBR asks for more than the road
# carries (maximum mode): the trailer brakes at its ABS limit; groups with a failed ABS stay at the driver.
xbr_deceleration: 8.0

# Tractor groups: the drive ABS keeps |kappa| near 4-6.5 %, the steer near 5-10 %.
steer:
  lock_slip: 0.3
  arm_slip: 0.15
  target_slip: 0.08
  limit_margin: 0.85
  # A failed-ABS group's limit doubles in about 0.7 s while its wheels roll (0.25/s took 3 s: the
  # saved training runs stopped a median 1.17, up to 1.48 x as far as with both ABS working).
  limit_rise_rate: 1.0
  limit_fall_rate: 1.5
drive:
  lock_slip: 0.3
  arm_slip: 0.15
  target_slip: 0.08
  limit_margin: 0.85
  limit_rise_rate: 1.0
  limit_fall_rate: 1.5
# The trailer ABS works at -10 to -20 % slip: its thresholds sit above that band.
trailer:
  lock_slip: 0.5
  arm_slip: 0.3
  target_slip: 0.15
  limit_margin: 0.7
  limit_rise_rate: 0.4
  limit_fall_rate: 1.0
