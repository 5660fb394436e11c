# Air brake system and ABS parameters (spec models.md sections 4-6; Dunn 2003 Ch. 2-3).
# Units are the ones in each key's name (psi, mph, ft_lb, s, ...); the loader converts to SI.
# Every value says where it comes from; "assumption" marks what the source does not give.
# Select a configuration by name: `load_brake_config('air_drum')` or `jackknife stop --brakes air_drum`.

pressure:
  pushout_psi: 7.0          # Ppo, push-out pressure (spec 4; Dunn 2003 eq. 2.4)
  linear_limit_psi: 20.0    # P0, end of the low-pressure straight line (spec 4; eq. 2.5)
  reservoir_psi: 110.0      # Pres, chamber pressure saturation (spec 4, "about 110 psi")
  fit_speed_range_mph: [20.0, 60.0]   # application speed clamped to the fitted range (spec 4)

# Torque fits Tb[ft lb] = C2 Pc^2 + C1 Pc + C0, Ci = ci2 V^2 + ci1 V + ci0 (Pc psi, V mph).
# Rows: C2, C1, C0; columns: V^2, V, 1 (Dunn 2003 Tables 2.4-2.7, read as spec 4 states).
brake_fits:
  steer_drum:               # 15 x 4 in drum, 20 in^2 chamber (Table 2.4)
    - [0.000331, -0.0259, 0.4262]
    - [-0.0433, 2.4617, 53.66]
    - [0.6582, -31.738, -201.3]
  drive_drum:               # 16.5 x 7 in drum, 30 in^2 chamber (Table 2.5)
    - [-0.000620, 0.0455, -0.7757]
    - [0.0311, -2.9823, 207.33]
    - [-0.3425, 38.555, -1286.1]
  trailer_drum:             # 16.5 x 7 in drum, 30 in^2 chamber (Table 2.6)
    - [-0.00023, 0.0191, -0.7024]
    - [0.0186, -2.431, 204.02]
    - [0.1065, 7.205, -1087.7]
  disc:                     # 430 mm air disc (Table 2.7)
    - [-0.00099, 0.0814, -1.7314]
    - [0.0986, -8.4106, 324.4]
    - [-0.6748, 69.392, -2533.7]

treadle:                    # control line at the treadle valve, tau dP/dt = Pref - P (spec 5; Dunn 2003 3.5)
  tau_rising_s: 0.110
  tau_falling_s: 0.060

chambers:                   # tau dPc/dt = Pcmd - Pc; tau from the chamber's state (spec 5, Table 3.2)
  steer:                    # 20 in^2
    tau_filling_s: 0.030    # while Pc <= push-out and rising
    tau_rising_s: 0.214
    tau_falling_s: 0.146
  drive:                    # 30 in^2
    tau_filling_s: 0.053
    tau_rising_s: 0.264
    tau_falling_s: 0.155
  trailer:                  # 30 in^2
    tau_filling_s: 0.053
    tau_rising_s: 0.212
    tau_falling_s: 0.200

# No load-dependent brake balance in either configuration (issue 15 asks for one only where the source
# or FMVSS 121 practice supports it): US air-braked tractors and trailers apply the treadle pressure to
# every axle whatever the load (the only proportioning in common use, the tractor's bobtail valve, acts
# with no trailer coupled), and Dunn 2003 drives the ECBS tractor's modulators with the driver's demand
# directly. On the empty rig the ABS alone keeps the over-braked drive and trailer axles off lock
# (docs/brakes.md).
configurations:
  air_drum:
    description: tractor air-drum brakes with pneumatic control; trailer air-drum
    tractor_control: pneumatic       # treadle lag and transport delays on the tractor (spec 5)
    brakes: {steer: steer_drum, drive: drive_drum, trailer: trailer_drum}
    # Chamber dynamics by axle position. Table 3.2 gives them per chamber size (steer 20 in^2,
    # drive and trailer 30 in^2).
    chambers: {steer: steer, drive: drive, trailer: trailer}
    hysteresis_ft_lb: {tractor: 416.7, trailer: 416.7}     # play width, Table 3.1
    transport_delay_s: {steer: 0.020, drive: 0.060, trailer: 0.300}   # treadle -> modulator, Table 3.1
  ecbs_disc:
    description: tractor ECBS (electronic control) with air disc brakes; trailer air-drum, pneumatic
    tractor_control: ecbs            # no treadle lag and no delay on the tractor; trailer stays pneumatic
    brakes: {steer: disc, drive: disc, trailer: trailer_drum}   # Dunn 2003 fits the 430 mm disc to all tractor axles
    # assumption: the disc-braked tractor keeps the chamber sizes and dynamics of Table 3.2
    chambers: {steer: steer, drive: drive, trailer: trailer}
    hysteresis_ft_lb: {tractor: 83.3, trailer: 416.7}      # Table 3.1
    transport_delay_s: {steer: 0.0, drive: 0.0, trailer: 0.300}       # Table 3.1

# ABS controllers (spec 6; Dunn 2003 3.8, 3.11, Table 3.3; the logic is described in
# sim_nodes/brakes/abs_controller.py). Issue 15: thresholds come from the wheel's own slip curve
# (longitudinal_tire below) and deceleration, not from a stop distance. The results on every load,
# brake system and surface are in docs/brakes.md (`jackknife brake-report`).
abs:
  tractor:                  # 4s/4m: sensed L1 R1 L2 R2; modulators L1, R1, L2+L3, R2+R3
    source_address: 0x0B    # can.md
    control_period_s: 0.010           # assumption (typical ABS ECU loop)
    computation_lag_periods: 1        # spec 6: one control period of computation lag
    # Slip thresholds as fractions of the tire's peak force on the rising (stable) side of its curve;
    # the loader turns them into slips (steer: hold 7.6 %, dump 11.3 %; drive: 5.6 % / 7.6 %; peak 16 %).
    # The dump starts before the peak because the wheel keeps slipping while the command is computed
    # (one period), the chamber exhausts (tau 146-200 ms, Table 3.2) and the play is taken up; the
    # cycle's excursions then straddle the peak (docs/brakes.md: mean slip in the cycle 8-15 %).
    # The drive axle is held further down its curve (spec 6: "drive axle more conservative"): its
    # lateral force is what keeps the tractor from jackknifing. At 90 % of the peak braking force the
    # friction circle leaves sqrt(1 - 0.9^2) = 44 % of the lateral capacity; with the steer axle's 98 %
    # every both-ABS brake-in-turn run jackknifed or nearly (checked on the study matrix).
    hold_force_fraction: {steer: 0.9, drive: 0.8}
    dump_force_fraction: {steer: 0.98, drive: 0.9}
    slow_threshold_factor: 2.0        # assumption: "slow ABS" raises both thresholds by this factor
    # Eq. 3.11: alpha_high when the wheel decelerates faster than K1 * a_ref / r + K2. K2 = 15 rad/s^2
    # (7.6 m/s^2 at the rim) is about what a stable wheel shows while the fastest (ECBS) application
    # builds: 60 kN m/s of torque rate against 20 mu Fz r^2 of slip stiffness (dry drive hub) makes
    # d kappa/dt ~ 0.3 /s, i.e. 8 m/s^2 at 27 m/s. Faster is a wheel leaving the stable side.
    accel_k1: 1.0                     # eq. 3.11, K1 (dimensionless)
    accel_k2_rad_s2: 15.0
    reapply_build_s: 0.010            # build-hold-build re-application, period about 60 ms (spec 6); one
    reapply_hold_s: 0.050             #   10 ms build pulse adds ~4 % of the gap to the supply (tau 264 ms)
    cycle_exit_s: 0.8                 # assumption: ABS cycle ends after this long without a dump
    min_speed_kph: 7.0                # assumption: ABS cut-out speed (below it the driver's pressure passes)
    reference:                        # reference speed and vehicle deceleration (abs_controller.py, step 2)
      decel_min_g: 0.2                # bounds of the ramp's slope (assumption; a truck brakes below 1 g)
      decel_max_g: 1.0
      decel_offset_g: 0.2             # the ramp falls this much faster than the estimate inside a cycle and
      decel_offset_idle_g: 0.3        #   before one (assumption): a reference below the vehicle only makes the
                                      #   estimated slip small (the wheels recover above it and re-sync it),
                                      #   one above it makes every wheel look slipping and dumps them
      decel_window_s: 0.2             # slope window of the rolling-wheel samples (lag ~0.1 s)
      # A dip counts as released once the ECU's chamber model (its valve timing against the chambers'
      # time constants) is down to this fraction of the pressure the wheel slipped at: then the brake
      # torque is at most half the tire's peak torque, and on this tire curve the wheel recovers to
      # below 3 % slip (mu_x = 0.5 at kappa = 2.8 %): the top of its recovery is the vehicle speed.
      release_pressure_fraction: 0.5
      top_window_s: 1.0               # two released tops further apart than this give no slope (assumption)
      # The vehicle's deceleration builds with its brakes: 0 to 0.8 g in ~0.4 s with the ECBS tractor
      # (no treadle lag, 30 ms filling), ~2 g/s. A wheel slowing faster is diving into lock.
      decel_rise_g_per_s: 2.0
    sensor:                           # plausibility checks on the sensed wheel speeds (assumption)
      max_speed_kph: 200.0            # above: erratic (FMI 2)
      max_rate_g: 200.0               # sample-to-sample change above this: abnormal rate (FMI 10)
    sensor_spn: [789, 790, 791, 792]  # J1939 wheel sensor ABS axle 1 L/R, axle 2 L/R (can.md)
  trailer:                  # 2s/2m: sensed L4 R4; modulators L4+L5, R4+R5
    source_address: 0xC8
    control_period_s: 0.010           # assumption (typical ECU loop; 20 ms gave 20 ms build pulses, too coarse)
    computation_lag_periods: 1
    # Further down the curve than the steer axle (hold 6.5 %, dump 9.3 %): the trailer chambers exhaust
    # slowest (tau 200 ms, Table 3.2) behind the widest play (416.7 ft lb), so the wheel overshoots the
    # dump threshold most. Spec 6's "trailer more aggressive (-10 to -20 %)" is Dunn's tire; on this
    # curve -20 % lies past the peak, and the trailer's mean slip in a cycle went above it (19-27 %).
    hold_force_fraction: {trailer: 0.85}
    dump_force_fraction: {trailer: 0.95}
    slow_threshold_factor: 2.0
    accel_k1: 1.0
    accel_k2_rad_s2: 15.0
    reapply_build_s: 0.010            # assumption: the trailer holds longer between pulses (80 ms period):
    reapply_hold_s: 0.070             #   its chamber dumps slowly (tau 200 ms) behind 416.7 ft lb of play, so an
                                      #   overshoot past the peak costs a deep dip
    cycle_exit_s: 0.8
    min_speed_kph: 7.0
    reference:                        # as the tractor's (one sensed axle: no wheel of the ECU stays rolling
      decel_min_g: 0.2                #   while the other cycles, so the held and released wheels carry it)
      decel_max_g: 1.0
      decel_offset_g: 0.2
      decel_offset_idle_g: 0.3
      decel_window_s: 0.2
      release_pressure_fraction: 0.5
      top_window_s: 1.0
      decel_rise_g_per_s: 2.0
    sensor:
      max_speed_kph: 200.0
      max_rate_g: 200.0
    # The trailer ECU numbers axles from its own front axle (axle 4 of the rig is its axle 1).
    sensor_spn: [789, 790]

# Longitudinal tire force coefficient mu_x(kappa) of `jackknife stop` and of the ABS thresholds above:
# Magic-Formula shape sin(C atan(B k - E (B k - atan B k))), normalised to peak 1, its B, C, E
# solved from the three targets below (assumption: typical truck tire; see
# sim_nodes/plant/longitudinal_tire.py). The plant's own curve (plant.yaml long_B/C/E: peak 17 %,
# locked 0.68) is a separate assumption; the thresholds above lie on the stable side of both.
longitudinal_tire:
  peak_slip: 0.16           # |kappa| at the peak (spec: near 15-20 %)
  sliding_ratio: 0.75       # mu_x at kappa = -1 (locked) / peak
  slip_stiffness: 20.0      # d mu_x / d kappa at 0 (normalised longitudinal stiffness)
