# Hitch-angle observer (EKF) and jackknife warning: tuning for jackknife_ros.observer.ekf.HitchObserver.
#
# Read by jackknife_ros.observer.config.load_observer_config("observer"). Every key is optional: a
# missing key takes the default declared in ObserverConfig / WarningConfig (with its unit, bounds
# and meaning; the README's parameter table lists them), which equals the value below (a test
# checks it). An unknown or repeated key, a wrong type, a value out of bounds or an inconsistent
# pair is a ConfigError naming this file and the key. Units are SI (m, s, rad, m/s, m/s²) unless
# the key name says otherwise (_deg, _deg_s).
#
# Source: Dunn 2003 Ch. 6 (spec models.md §8). The source's tuning, as it printed it, for the
# measurement vector (Ay, r, q, γ) and a 100 Hz discrete filter:
#   R  = [[2.5e-3, 1.2656e-4, 0, 0], [1.2656e-4, 5.0625e-2, 2.5629e-2, 0],
#         [0, 2.5629e-2, 5.0625e-1, 0], [0, 0, 0, 5.0625e-1]]
#   Q  = diag(2.5e-9, 5.0625e-8, 5.0625e-8, 5.0625e-8)      (per 10 ms step)
#   P0 = R, x0 = 0; zero pseudo-measurements of q and γ.
# i.e. σ_Ay = 0.05, σ_r = 0.225 (deg/s), pseudo σ_q = σ_γ = 0.7115, Q std 5e-5 / 2.25e-4 per step.
# Where a value below differs, the comment on it says why. The numbers quoted as evidence are from
# the synthetic runs of jackknife_ros.evaluation.scoring.scenario_library (see test/test_ekf.py).
description: >-
  Hitch-angle EKF on the nonlinear 4-state observer model (Dunn 2003 Ch. 6) with phase-plane
  jackknife warning; source tuning as the starting point, changes explained per key.

# The vehicle the observer assumes (config/vehicle_<name>.yaml). The source ran the observer with
# the half-GVW parameters; the CLI and the studies override it per run (wrong-payload sensitivity).
vehicle: half_gvw
# Surface friction the tire model assumes when nothing better is known (source: the test surface,
# 0.55 for its high-μ runs). The node may update it at run time (HitchObserver.set_friction).
friction_mu: 0.55

model:
  # RK4 sub-step limit. Source: fixed 10 ms RK4 (Appendix D); same value, sub-stepped only when a
  # frame gap is longer than this.
  max_step: 0.01
  # Per-axle loads from measured ax/ay (quasi-static load transfer) instead of the source's
  # hand-tuned scale factors 1.0–1.8 (spec §2 "going beyond the source").
  load_transfer: true
  # Low-pass (first order) on the accelerations that set the loads, s. Not in the source (it had
  # no load model); 0.1 s removes the 10 Hz sensor noise without delaying the load transfer of a
  # brake application (chamber rise ≈ 0.3 s) noticeably.
  accel_filter_time_constant: 0.1
  # Tire shape coefficients are re-evaluated only when the filtered ax or ay moved this much, m/s²
  # (≈ 0.3 % of an axle's load; far below the load model's own error). Speed only, not accuracy.
  load_refresh_accel_step: 0.05
  # How the lateral tire curve scales with the assumed friction μ (friction_mu): p in
  # F(α; μ) = (μ/0.95)·F(α·(0.95/μ)^p). Source (eq. 5.90): p = 0, the whole curve, cornering
  # stiffness included, shrinks with μ. 1 is the Magic Formula's own friction scaling (peak ∝ μ,
  # cornering stiffness kept), which is how measured truck tires behave on wet roads. Changed to 1
  # on evidence from the plant brake-in-turn matrix (seeds 0-3; the plant's tire model is not fed
  # to the observer, only the choice between the two textbook scalings was made on results): with
  # p = 0 and μ 0.55 assumed, the tires had 58 % of their cornering stiffness on every road, the
  # estimated hitch rate kept diverging after the truth bent back, and 4-7 ABS-on runs per seed
  # whose truth stays inside the box raised CAUTION; with p = 1 (and the prediction's inflection
  # test below) 0-2 do. Cost: on μ 0.3 with μ 0.55 assumed the peak force is overestimated.
  # The same scaling applies to the slip ratio of the eq. 5.89 derating (similarity method of
  # combined slip: on low friction a slip ratio uses more of the grip and leaves less for
  # cornering; eq. 5.89 was fitted on a high-friction surface). Issue #10, 300 training runs: with
  # both ABS cycling on μ 0.3 (|κ| ≈ 0.15 on every axle) the derating at the unscaled slip kept 66 %
  # of the lateral force, the estimate diverged from the truth (hitch angle 17-32° where the truth
  # peaked at 7-11°) and 7 stable runs raised a WARNING; scaled, none did and the p95 hitch-angle
  # RMS error while |γ| < 10° fell from 9.4° to 6.1°, early detection unchanged.
  friction_slip_exponent: 1.0

ekf:
  # x0: source x0 = 0 (unchanged).
  initial_state: [0.0, 0.0, 0.0, 0.0]
  # Initial standard deviations of [v m/s, r rad/s, q rad/s, γ rad]. Source P0 = R (a measurement-
  # space matrix, with the r entry in deg/s); here in state units: 0.3 m/s side slip, 0.03 rad/s
  # yaw rate (1.7°/s), 0.03 rad/s hitch rate and 0.05 rad (2.9°) hitch angle cover a start on a
  # curve, without the source's 0.71 rad (41°) on γ, which made the first second's estimate
  # meaningless for the warning.
  initial_std: [0.3, 0.03, 0.03, 0.05]
  # Continuous process-noise densities (variance per second) of [v, r, q, γ]. Source Q per 10 ms
  # step ≈ densities (2.5e-7, 5.1e-6, 5.1e-6, 5.1e-6): with those the filter trusts its model
  # almost completely, which is right only if the model is the plant. Here the observer must stay
  # within 0.5° with the payload 30 % wrong, μ wrong and a plant with tire relaxation lengths the
  # model lacks, so v, r and q get densities that let the measurements correct the model's
  # accelerations; γ's own density stays tiny (γ̇ = q is exact kinematics).
  process_noise_density: [0.02, 1.0e-3, 2.0e-3, 1.0e-6]
  # Yaw-rate measurement σ, rad/s. Source σ_r = 0.225 deg/s (0.0039 rad/s); raised to 0.006 rad/s
  # (0.34°/s) to cover a MEMS gyro's noise after the 10 Hz low-pass plus its residual bias.
  yaw_rate_std: 0.006
  # Lateral-acceleration σ, m/s². Source 0.05; raised to 0.15 because Ay is predicted from the tire
  # model, whose error under wrong payload or μ is larger than the accelerometer noise (and the
  # accelerometer also sees roll and road crown, which the planar model does not).
  lateral_accel_std: 0.15
  # Hitch rate q from wheel speeds, σ in rad/s: the trailer's yaw rate (R4 − L4) / track minus the
  # tractor's from its steer axle, (R1 − L1) / (track · cos δ). Their difference carries about
  # 0.02 rad/s of noise (0.02 m/s per wheel over a ~2 m track); σ = 0.1 was chosen on the
  # detection study's training runs (0.025, 0.1 and 0.2 compared: 0.1 had the fewest false alarms
  # and the lowest median error), because with the filter's generous process noise on q a σ near
  # the raw noise lets γ integrate the wheels' slow error. Beyond the source: yaw rate and lateral
  # acceleration see q only through the tire
  # model, and taking both yaw rates from wheels keeps the gyro's bias out of q. Used only while
  # both wheel pairs roll freely (inputs.free_rolling_*, no ABS control): a braked pair slips
  # unevenly, and its difference then says nothing about yaw. 0 switches it off. Assumes matched
  # tire radii left and right on both axles: a mismatch ε reads as u·ε/track (0.2 % at 20 m/s:
  # 0.02 rad/s), which the gate would let through: the ratios are learnt on straight road
  # (inputs.radius_ratio_*).
  wheel_hitch_rate_std: 0.1
  # Not used for this long (s) after a (re-)initialisation: with P at its initial values a noisy
  # hitch rate gets a large gain, and its first samples' error was integrated into γ (up to 0.9°
  # in the synthetic step runs).
  wheel_hitch_rate_settle_time: 1.0
  # Source: zero pseudo-measurements of q and γ. Dropped (false): they pull the estimate toward
  # zero articulation, i.e. toward "no jackknife", exactly when it matters; with load transfer and
  # the analytic Jacobian the filter is observable without them. Kept as an option for comparison.
  pseudo_measurements: false
  # Pseudo-measurement σ (source: sqrt(5.0625e-1) = 0.7115), used only if pseudo_measurements.
  pseudo_hitch_rate_std: 0.7115
  pseudo_hitch_angle_std: 0.7115
  # NIS gate per scalar measurement (χ² with 1 dof, p = 0.001). Not in the source (no gating).
  gate_nis: 10.83
  # Standard deviation caps of [v, r, q, γ]; hitting one is flagged (COVARIANCE_CAPPED). Not in the
  # source; they keep a long predict-only stretch from producing a meaningless P.
  max_std: [3.0, 0.5, 0.5, 0.35]

inputs:
  # A measurement older than this (s) is stale: predict-only for it. Two 100 Hz periods + margin.
  max_age: 0.05
  # Stamps up to this far in the future of the frame time are accepted (clock jitter), s.
  future_tolerance: 0.005
  # Physical range checks: outside = out of range, not used (flagged).
  yaw_rate_limit: 3.0              # rad/s (172°/s)
  lateral_accel_limit: 15.0        # m/s² (1.5 g: a truck rolls over well below)
  longitudinal_accel_limit: 15.0   # m/s²
  wheel_speed_limit: 60.0          # m/s (216 km/h)
  # Hand-wheel angles beyond this factor × the vehicle's hand-wheel limit are invalid.
  handwheel_limit_margin: 1.1
  # Last good steer is held this long (s) before STEER_LOST is flagged.
  steer_hold_time: 0.5
  # Below this speed (m/s) the slip ratio is not computed (division by speed).
  slip_min_speed: 1.0
  # A wheel pair's speed difference is a yaw-rate measurement only while neither wheel is braked:
  # below this pedal fraction and with the axle's mean slip under this. Over these, one wheel of a
  # braked pair slips more than the other (load transfer in the turn, ABS cycling) and the
  # difference is off by several °/s.
  free_rolling_max_demand: 0.02
  free_rolling_max_slip: 0.02
  # Those pairs' tire-radius mismatch, (rR − rL) / (rR + rL), learnt on a straight road (filtered
  # lateral acceleration under straight_lateral_accel, m/s², above radius_ratio_min_speed, m/s)
  # with radius_ratio_time_constant (s; 0 = off), limited to ±radius_ratio_limit: unlearnt, 0.2 %
  # reads as 0.02 rad/s of yaw at 20 m/s. Judged by a_y, not by the gyro, whose bias is learnt
  # against these wheels.
  radius_ratio_time_constant: 20.0
  radius_ratio_min_speed: 8.0
  straight_lateral_accel: 0.1
  radius_ratio_limit: 0.02
  # Use trailer wheel speeds for the trailer axles' slip when the trailer ABS publishes them
  # (beyond the source, which had tractor wheel speeds only).
  use_trailer_wheel_speeds: true

speed:
  # Forward speed: a two-state Kalman filter on speed and accelerometer bias (not in the source,
  # which took the speed as known). Its measurement is the consensus of the axles whose speeds agree
  # within consensus_tolerance (m/s) + consensus_tolerance_rel × speed, free-rolling axles (steer,
  # trailer) preferred: one spinning, slipping or faulty axle cannot drag it, and agreeing wheels
  # always re-anchor it (the old estimate, clamped to what ax allowed, latched above the truth after
  # a wheel spin or on the accelerometer's v·r term in a curve). Under braking (a_x below
  # −braking_decel, m/s²) every wheel may slip together: the fastest is used as a lower bound only,
  # the speed is dead-reckoned from a_x in between.
  consensus_tolerance: 0.3
  consensus_tolerance_rel: 0.015
  braking_decel: 0.8
  # Wheel-speed measurement noise (m/s; ABS tone-wheel jitter plus the 1/256 km/h resolution).
  wheel_speed_std: 0.05
  # Accelerometer white noise (m/s²/√Hz), bias random walk (m/s³/√Hz), initial bias σ and clamp
  # (m/s²); without a usable a_x its last low-passed value is held, uncertain by fall_noise (m/s²).
  accel_noise_density: 0.05
  accel_bias_walk: 0.002
  accel_bias_initial_std: 0.1
  accel_bias_limit: 0.5
  fall_noise: 2.0
  # A wheel measurement further than gate σ from the prediction is not used (disagreeing wheels).
  gate: 4.0
  # σ of the speed estimate above which SPEED_LOST is flagged (m/s): 2.5 σ = 0.5 m/s.
  std_limit: 0.2

time:
  # A gap between frames longer than this (s) re-initialises the filter.
  max_gap: 0.5

kinematic:
  # Below speed_enter (m/s) the dynamic model (slip angles divide by u) is replaced by the no-slip
  # kinematic hitch model; above speed_exit the EKF resumes. Not in the source (it ran at speed).
  # Chosen on the detection study's 700 training runs (issue #10): the end of a braked stop is where
  # the EKF's articulation error grew (on its 40 worst runs 98.6 % of the squared error at < 12 m/s,
  # RMS 9-11 deg below 8 m/s, the kinematic model's 5-8 deg there): the yaw rate and Ay carry
  # little of the hitch dynamics at walking-to-cycling speeds and the tires' slip angles, divided
  # by u, are what the model gets most wrong. Enter/exit 2.5/3.5 (before): false alarms 10/490,
  # RMS p95 4.30 deg; 4/5: 10, 3.83; 5/6: 9, 3.57; 6/7: 10, 3.62; 7/8: 11, 3.84; 8/9: 15, 4.06
  # (early alarms 73/78 jackknifes and 171/210 positive runs at every setting). 4/5 is the band in
  # which the warning is disarmed (warning.disarm_speed/arm_speed): the no-slip model has no tire
  # dynamics to warn from, so the warning never runs on it (test_ekf checks the shipped file). 5/6 let
  # it run on the kinematic estimate between 4 and 5 m/s, which raised two held-out false alarms.
  speed_enter: 4.0
  speed_exit: 5.0
  standstill_speed: 0.3
  # Process noise of γ in kinematic mode (rad²/s) and the γ σ assumed when powered up slowly.
  hitch_angle_noise_density: 1.0e-5
  initial_hitch_angle_std: 0.35

gyro_bias:
  # Learn the gyro bias while standing still (all wheel speeds ≈ 0 for standstill_time, s) with a
  # first-order filter of time_constant (s), limited to ±limit (rad/s). Not in the source.
  learn_at_standstill: true
  standstill_time: 1.0
  time_constant: 3.0
  # While rolling (the steer axle's wheels rolling freely, inputs.free_rolling_*, above
  # rolling_min_speed, m/s), learn it against the yaw rate those wheel speeds give,
  # (R1 − L1) / (track · cos δ), with rolling_time_constant (s; 0 = off): a truck that never stops
  # long would otherwise keep its turn-on bias. The wheels' radius mismatch is taken out first
  # (inputs.radius_ratio_*).
  rolling_time_constant: 10.0
  rolling_min_speed: 5.0
  limit: 0.05

divergence:
  # Re-initialise when the NIS per measurement (each rejected one counted as gate_nis), low-passed
  # with nis_time_constant (s), stays above nis_level for nis_time (s), or after
  # max_consecutive_rejections consecutive steps each with a measurement rejected by the gate; not
  # within grace_time (s) of a (re-)initialisation. Not in the source.
  nis_time_constant: 1.0
  nis_level: 8.0
  nis_time: 1.0
  max_consecutive_rejections: 30
  grace_time: 1.0
  # No usable yaw rate or lateral acceleration for this long (s): the model runs on the steer
  # alone, the estimate is flagged ESTIMATE_UNSUPPORTED, the articulation held and the warning
  # disarmed with that reason (issue #14). Also when braking with every tractor wheel speed lost.
  max_predict_only_time: 0.5
  # A hitch-angle estimate beyond this (rad; 90°, where the trailer meets the cab) is a diverged
  # filter, not a state: re-initialise (not in the source). Seen with every wheel locked (ABS off),
  # where the derated tires leave γ almost unobservable and the estimate drifts.
  max_hitch_angle: 1.5707963267948966

prediction:
  # The warning's time-to-limit prediction integrates the model in steps of this (s) ...
  step: 0.05
  # ... with the wheel slips low-passed with this time constant (s), so that ABS cycles do not
  # dominate it.
  slip_time_constant: 0.15
  # Slip trend (not in the source): a wheel on its way to lock is predicted locked before it is.
  # The slips are also low-passed with slip_trend_time_constant (s) and differentiated (same
  # filter); an axle whose slip falls faster than slip_trend_min_rate (1/s) has its slip
  # extrapolated along that trend for up to slip_trend_horizon (s) of the prediction (clipped at
  # -1, lock), the tires re-derated every prediction step. Evidence (plant brake-in-turn matrix,
  # seeds 0-3): on the non-ABS jackknife runs the median CAUTION lead grew 0.28 -> 0.33-0.38 s and
  # the shortest 0.11 -> 0.17 s (with min_outward_accel below). min_rate 0.5/s keeps the slow
  # slip drift of ABS-modulated wheels (< 0.3/s) out: with min_rate 0 the half-GVW μ 0.55 ABS-on
  # runs, whose truth stays inside the box, raised CAUTION on seeds 1 and 2. Locking wheels fall
  # at 1-4/s. slip_trend_horizon 0 restores the held-slip prediction. The trend is not applied to
  # the axles of an ABS ECU the bus reports working (ready or active): a working ABS dumps at its
  # dump slip, so a fast-falling slip there starts a cycle, it does not end in lock (issue #10,
  # training runs: removed the CAUTION of the fixed run bit-empty-mu030-abson-drum-full and one of
  # a training run, both inside the box; no early detection lost). Unknown or failed: trend kept.
  slip_trend_time_constant: 0.05
  slip_trend_horizon: 0.3
  slip_trend_min_rate: 0.5
  # Inflection (not in the source's form, its idea): the predicted trajectory no longer counts as
  # diverging once its |q| has fallen below this fraction of its predicted peak (0 disables): it
  # is approaching a steady state. With the steer held that steady state can lie outside the box
  # in a hard ABS stop in a curve, which a driver following the road never reaches (plant ABS-on
  # μ 0.55 runs: prediction settling near 10° while the truth peaked at 6°). Jackknife predictions
  # leave the box with |q| still growing, so their lead times were unchanged. Chosen on seed 0:
  # 0.85 and 0.95 both silence the ABS-on runs that stay inside the box; 0.85 keeps more CAUTION
  # lead on the ABS-on μ 0.3 runs whose truth does leave it (8-18°). Seeds 1-3: 4 ABS-on
  # inside-the-box runs alert with 0.85, 3 with 0.95, 16 with 0 and friction_slip_exponent 0.
  # A predicted crossing of the hitch-angle limit counts only while the predicted |q| still grows
  # there (a crossing of the rate limit always counts): a trajectory that reaches 8° with its rate
  # already falling has inflected, it is the tail of a swing the driver is correcting, not a
  # divergence (issue #10, training runs: false alarms 11 -> 10 of 141, no early detection lost).
  inflection_fraction: 0.85

observability:
  # Low-observability regime (not in the source; issue #5). With every wheel locked (ABS off) the
  # derated tires leave γ almost unobservable from yaw rate and Ay: the NIS stays small while the
  # estimate follows the model's hitch acceleration, and on the detection study (seed 0) it ran to
  # 50-90° on runs whose truth stayed within ±8° and raised a CAUTION/WARNING on that drift (7 of
  # the 20 false alarms; every one after all axles locked, whereas every jackknife run's first
  # alarm came while the drive axle slip was still ≈ -0.1, before the lock). So: while the
  # low-passed slip magnitude (prediction.slip_time_constant) of EVERY axle is ≥ lock_slip_enter
  # (until one falls below lock_slip_exit) the hitch-rate estimate decays to zero with
  # hitch_rate_time_constant (s; "articulation held", a dead-reckoned model instead of the
  # unobservable dynamic one), γ's variance grows with hitch_angle_noise_density (rad²/s; σ_γ
  # reaches the 4° validity limit in ≈ 3 s), the output is flagged LOW_OBSERVABILITY and marked
  # invalid, so the warning freezes (warning.py) instead of alarming or clearing on it. An axle
  # whose slip is not measured (trailer without wheel speeds) never counts as locked. The same
  # hold (without the extra variance) applies whenever σ_γ already exceeds half the box (estimate
  # invalid anyway, e.g. ABS cycling below 9 m/s on μ 0.3), so that an unobserved estimate cannot
  # integrate itself to 60°. Seed 0: false alarms 20 -> 13 of 60 stable runs, p95 hitch-angle
  # RMS error while |γ| < 10° 26.1° -> 8.0°, jackknife early alarms 54/54 with unchanged lead.
  # enabled: false restores the previous behaviour.
  enabled: true
  lock_slip_enter: 0.4
  lock_slip_exit: 0.25
  hitch_rate_time_constant: 0.1
  hitch_angle_noise_density: 1.5e-3

warning:
  # Safe box on the hitch phase plane. Source: ±8°, ±8°/s ("arbitrary"); unchanged.
  hitch_angle_limit_deg: 8.0
  hitch_rate_limit_deg_s: 8.0
  # WARNING: outside the box for warning_confirm_time (s, 1.5 frames: one noisy sample is not
  # enough); held at least warning_min_hold (s); released after warning_release_time (s) inside
  # the box scaled by release_fraction (hysteresis). latch_warning holds it until reset/standstill.
  warning_confirm_time: 0.015
  warning_min_hold: 2.0
  warning_release_time: 1.0
  release_fraction: 0.75
  latch_warning: false
  # The level changes only while σ_γ ≤ valid_std_fraction × hitch_angle_limit (else frozen and
  # WARNING_DISARMED says why). Was 0.5 (4°); 0.25 (2°) on training evidence (issue #10, 300
  # training runs): with ABS cycling on μ 0.3 at 10 m/s the hitch rate estimate of one run drifted
  # to 8°/s (truth 0.8°/s) while σ_γ grew to 3.9°, and a 4-s WARNING followed; no early alarm lost.
  valid_std_fraction: 0.25
  # CAUTION: diverging (γ·q > 0, |q| ≥ min_outward_rate, q·q̇ > 0) and predicted time to leave
  # the box ≤ caution_time_to_limit (s), for caution_confirm_time (s); kept while the time to
  # limit stays ≤ caution_release_time_to_limit (s, hysteresis); held at least caution_min_hold;
  # released after caution_release_time (s) of the keep condition being false. The source's early
  # detection ("change of inflection") made precise; it gave > 0.5 s before the limits.
  # Chosen on the training runs by the detection study's rule (docs/detection.md, threshold
  # sweep; 300 training runs: no threshold meets the false-alarm target, 0.25 s has the fewest:
  # 4 of 210 stable runs, all from the brake risk); was 1.5 s (16 of 210). The brake-risk
  # prediction has its own threshold below. Cost where the bus carries no brake status (divergence
  # path only): on the synthetic locked-drive jackknifes the lead before the box exit falls from
  # 0.39 / 0.31 s to 0.15 s.
  caution_time_to_limit: 0.25
  caution_release_time_to_limit: 2.5
  caution_confirm_time: 0.05
  # CAUTION from the brake-risk prediction (brake_risk below): predicted box exit within
  # caution_risk_time_to_limit (s), confirmed for caution_risk_confirm_time (s). Its inputs are
  # the pedal and the ABS states off the bus, not the noisy estimate, so it needs no confirmation,
  # and its prediction (a lock the brakes will force) is more certain than a diverging estimate's
  # extrapolation, so it keeps the longer horizon. Training runs (issue #10, 300): with the
  # divergence threshold at 0.5 s, a shared threshold delayed the failed-ABS alarms (median lead
  # before the box exit 0.42 s); apart, 1.5 s and no confirmation: 0.54 s, 2 more false alarms
  # (both-ABS-off runs on μ 0.3 that articulate to 10° once slow).
  caution_risk_time_to_limit: 1.5
  caution_risk_confirm_time: 0.0
  caution_min_hold: 1.0
  caution_release_time: 0.5
  min_outward_rate_deg_s: 1.0
  # Also diverging when the hitch acceleration points outward (γ·q̇ > 0) by at least this much
  # (deg/s², 0 disables), whatever the sign of q. Not in the source. A Phase II jackknife starts
  # from the curve's steady articulation with q ≈ 0 (or still returning): its q̇ is outward
  # 0.05-0.1 s before q passes min_outward_rate (plant runs: shortest lead 0.11 -> 0.14 s alone).
  # Stable steering responses also have outward q̇ briefly; the predicted time to limit rejects
  # them (no new alarm on the linear-range, dlc-curve, yard-turn or ABS-on runs, seeds 0-3).
  min_outward_accel_deg_s2: 5.0
  # With the model prediction, also diverging when |q| grows beyond this fraction of the rate limit,
  # whatever the sign of γ (0 disables). Not in the source. A trailer swinging back through the
  # lane's articulation leaves the box through the rate limit while γ still points the other way;
  # the branches above never saw that exit coming (the alarm came 0.01-0.15 s after it).
  # Training runs (issue #10, 700): early alarms on jackknife runs 59 -> 73 of 78, on all positive
  # runs 145 -> 173 of 210, false alarms 12 -> 14 of 490 stable; 0.25 and 0.5 gave the same.
  rate_approach_fraction: 0.5
  # First-order low-pass (s) on the estimator's hitch acceleration q̇ for the divergence test (0:
  # none). Not in the source. q̇ is a model output at the posterior and noisy with ABS or locked
  # wheels; unfiltered, the test flickered and a μ 0.3 tractor-lock jackknife (seed 1) raised its
  # CAUTION 0.46 s after the box exit instead of 0.18 s before. 0.05 s: 5 frames.
  hitch_accel_time_constant: 0.05
  # 'model': the EKF integrates its own model forward (steer, speed trend and filtered slips held);
  # 'trend': constant-hitch-acceleration extrapolation (what the baselines use).
  prediction: model
  prediction_horizon: 2.5
  # False-alarm suppression: disarmed below disarm_speed, re-armed above arm_speed (m/s). A
  # jackknife developing entirely below 18 km/h is therefore not warned (see warning.py).
  arm_speed: 5.0
  disarm_speed: 4.0
  standstill_speed: 0.5

sensor_checks:
  # Sensor fault detection and isolation (not in the source; issue #14; jackknife_ros/observer/
  # faults.py). Signal checks first, per channel and with no model; then cross-checks between the
  # redundant sensors. A faulted channel is not used (a faulted hand wheel is replaced by the steer
  # the yaw rate implies) until it has agreed with its witnesses for readmit_time. enabled: false
  # turns both layers off (range checks stay).
  enabled: true
  # Jump test: a change larger than max_rate × (time since the last trusted sample, ≤ 50 ms) +
  # jump_margin is no physical signal. Rates are above what the rig does, jackknifes included
  # (plant runs, per 10 ms frame with sensor noise: wheel treads ≤ 3.0 m/s when a wheel locks, yaw
  # rate ≤ 0.011 rad/s, a_y ≤ 0.23 m/s², a_x ≤ 0.28 m/s², hand wheel ≤ 0.14 rad) and below what a
  # broken sensor, a wrong sign or a stuck-at fault does in one frame. Margins are several times
  # each channel's noise.
  yaw_rate_max_rate: 5.0              # rad/s²
  yaw_rate_jump_margin: 0.03          # rad/s
  lateral_accel_max_rate: 40.0        # m/s³
  lateral_accel_jump_margin: 0.5      # m/s²
  longitudinal_accel_max_rate: 40.0   # m/s³
  longitudinal_accel_jump_margin: 0.5 # m/s²
  handwheel_max_rate: 30.0            # rad/s (≈ 1700°/s: beyond any driver)
  handwheel_jump_margin: 0.05         # rad
  wheel_speed_max_rate: 600.0         # m/s² at the tread
  wheel_speed_jump_margin: 0.5        # m/s
  # One-sample spikes: the previous sample stood out from both neighbours by more than this.
  yaw_rate_spike: 0.03
  lateral_accel_spike: 0.6
  longitudinal_accel_spike: 0.6
  handwheel_spike: 0.06
  wheel_speed_spike: 1.0
  # Stuck: bit-identical readings for this long (s; 0 = off). Every channel of a real MEMS IMU and
  # of an ABS tone wheel carries noise above its J1939 resolution, so a frozen value is a fault. A
  # steering-angle sensor may read constant while the hands are still: on a vehicle whose sensor
  # does, set handwheel_stuck_time to 0 (a wrong frozen value is still caught by the cross-check).
  yaw_rate_stuck_time: 0.3
  lateral_accel_stuck_time: 0.3
  longitudinal_accel_stuck_time: 0.3
  handwheel_stuck_time: 0.4
  wheel_speed_stuck_time: 0.3
  wheel_speed_stuck_floor: 1.0        # m/s: a wheel at rest reads a constant 0
  # This many jumps/spikes/stuck onsets within erratic_window (s) make a channel erratic.
  erratic_events: 3
  erratic_window: 0.5
  # An erratic channel is used again after this long (s) without an event: 20 samples of a sensor
  # that was spiking or noisy (a noise burst of 2 m/s on a hub has events in most samples; a
  # spike train every 0.1 s never leaves it quiet that long), not the whole window.
  erratic_quiet_time: 0.2
  # Cross-checks (analytic redundancy), above min_speed (m/s), residuals low-passed with
  # cross_check_time_constant (s). Each fails after its *_time (s) beyond its tolerance.
  readmit_time: 0.3
  # A yaw rate or a_y re-admitted after a fault whose sample the filter's gate rejects within this
  # (s) is faulted again: a 1.5 m/s² a_y bias passed the u·r cross-check during a brake-in-turn
  # (its v̇ is not small), the gate rejected every sample and the filter re-initialised on it.
  readmit_probation: 1.0
  min_speed: 3.0
  # hub speed vs the rig's (speed estimate ± half track × yaw rate): m/s + rel × speed
  hub_tolerance: 0.6
  hub_tolerance_rel: 0.04
  hub_time: 0.15
  # Under braking a hub is judged by its recovery envelope: the tops of its ABS recoveries (where
  # the wheel rolls at its ground speed again), carried down at the rig's deceleration plus this
  # leak (m/s²), so that a sensor reading high by a bias is seen through the whole ABS cycle, not
  # only for the ~0.1 s of each top. The leak forgets a top within about one cycle.
  hub_top_leak: 2.0
  # Under braking a faulted hub comes back after this long (s; about one ABS cycle on the
  # plant's stops) never above the rig's speed, and only if it has reached that speed (the top of
  # an ABS recovery) since the fault: a hub reading zero never does, a biased one shows its bias
  # again at its next top.
  hub_top_age: 0.6
  # While the tractor ABS cycles the wheels, the low-passed (s) rate of the fastest tractor hub is
  # the rig's deceleration as the ABS sees it (its recoveries keep that hub a near-constant slip
  # below the rig's speed: within 0.2-0.4 m/s² of it through a 0.55-μ stop). Without a usable a_x
  # the speed is dead-reckoned on it, and it re-admits an accelerometer latched during the stop.
  wheel_decel_time_constant: 0.4
  # gyro vs the yaw rate of the unbraked steer axle's wheel-speed difference: rad/s + rel × |r|
  # (plant runs, clean sensors: residual ≤ 0.012 rad/s)
  yaw_rate_tolerance: 0.03
  yaw_rate_tolerance_rel: 0.1
  yaw_rate_time: 0.2
  # lateral accelerometer vs u·r (steady-state kinematics; not while an axle slides, when the
  # rig's v̇ is large): m/s² + rel × |u·r| (plant runs, clean: residual ≤ 0.6 m/s² in a 4° steer step)
  lateral_accel_tolerance: 0.8
  lateral_accel_tolerance_rel: 0.2
  lateral_accel_time: 0.2
  # longitudinal accelerometer vs the wheels' consensus speed derivative (not braking): m/s²
  longitudinal_accel_tolerance: 0.6
  longitudinal_accel_time: 0.2
  # hand wheel vs the yaw rate its steady-state gain predicts (lagged by yaw_lag_time_constant, s),
  # only below handwheel_max_lateral_accel (m/s²) and not braking: near the friction limit the
  # tires saturate, and a plough-out is physics, not a sensor fault.
  handwheel_tolerance: 0.04
  handwheel_tolerance_rel: 0.35
  handwheel_time: 0.4
  handwheel_max_lateral_accel: 2.0
  # An axle slipping beyond this (|κ|) may let the rig slide: no a_y = u·r check then.
  sliding_slip: 0.3
  cross_check_time_constant: 0.15
  yaw_lag_time_constant: 0.35

brake_risk:
  # The brake-risk prediction (not in the source; issue #10; jackknife_ros/observer/brake_risk.py).
  # With the brake demand and the ABS states on the bus (EBC1, DM1), an axle whose ABS has failed
  # is predicted to lock once its brake torque would exceed μ·F_z·r_w; the model is integrated
  # forward with that lock and CAUTION is raised when the box exit is predicted within the
  # warning's caution_risk_time_to_limit (cause: drive → tractor jackknife, trailer → trailer swing,
  # steer → plough-out). Axles with a working ABS get no predicted lock.
  enabled: true
  demand_threshold: 0.05          # pedal fraction from which the prediction runs
  # The demand the prediction holds is the pedal's, plus its low-passed rate times this (s): a
  # driver pressing the pedal keeps pressing for a moment (the full and half treadle ramps take
  # 0.3 and 0.5 s). Was 0.2; 0.4 on the training runs (issue #10, 300): median lead before the box
  # exit 0.54 -> 0.61 s, alarms 0.05 s earlier on 29 of 82 braked positive runs, one more false
  # alarm (both ABS off, μ 0.3).
  demand_lookahead: 0.4
  # Brake torque per axle at full demand (N·m): steer, drive, trailer; Dunn 2003 air-drum fits at
  # 40 mph and 100 psi (7 065, 14 008, 9 961 ft·lb per brake, two brakes per axle), linear above
  # push-out. An assumption about the brakes fitted: set them for the vehicle (the simulator's
  # harnesses do, per scenario: sim_nodes.brakes.config.observer_config_for_brakes; an ECBS tractor
  # with disc brakes has 35.6 kN·m on the steer axle and no tractor delay).
  axle_torque_full: [19.2e3, 38.0e3, 27.0e3]
  pushout_fraction: 0.064         # push-out / reservoir pressure (7 / 110 psi, Dunn 2003 §2)
  valve_delay: [0.02, 0.06, 0.30] # s, treadle valve to the steer, drive and trailer modulators (Table 3.1)
  chamber_time_constant: 0.26     # s, drive chamber rising (Table 3.2)
  # A wheel whose brake wins reaches its slip peak (then locks) in ω·J/(T − μ F_z r) s (its spin
  # stopped by the excess torque), at least lock_ramp_min; spin inertia per axle (kg·m², both hubs:
  # 11 per single steer hub, 22 per dual hub, spec §1.3). The loads are taken at the braked
  # deceleration load_decel × μ g (load transfer onto the steer axle).
  lock_ramp_min: 0.05
  axle_spin_inertia: [22.0, 44.0, 44.0]
  load_decel: 0.5
  capacity_margin: 1.0            # × μ·F_z·r_w before a lock is predicted
  period: 0.05                    # s between predictions
  horizon: 1.5                    # s
  max_age: 0.3                    # s: an older brake status is not used (EBC1 every 0.1 s)

estimates:
  # Online friction and mass estimates (not in the source; issue #10;
  # jackknife_ros/observer/road_estimates.py). μ starts at friction_mu (σ friction_initial_std),
  # is never below lower_bound_margin × the friction in use √(a_x² + a_y²)/g, and never above
  # (friction in use)/abs_efficiency once the rig has braked steadily (|ȧ_x| ≤ steady_jerk, m/s³)
  # for steady_time (s) with both ABS cycling and every measured axle slipping within slip_band
  # (near its peak: the rig then uses at least abs_efficiency × μ); friction_walk (1/√s) lets it
  # follow the road. The first version measured μ = used/0.85 whenever both ABS were active and
  # read a μ 0.55 road as 0.15-0.4 on the brake-in-turn runs (an ABS starts cycling while the
  # deceleration still builds): three new false CAUTIONs; so only bounds, at steady braking.
  friction: true
  friction_initial_std: 0.2
  friction_walk: 0.02
  friction_min: 0.1
  friction_max: 1.2
  abs_efficiency: 0.7
  steady_time: 0.3
  steady_jerk: 2.0
  min_speed: 5.0                  # m/s: below it slips and ABS cut-outs say little (μ and mass)
  correlated_samples: 20.0
  lower_bound_margin: 1.05
  slip_band: [0.05, 0.3]
  # The rig's mass from deceleration per brake force before any wheel slips (|κ| ≤ mass_max_slip),
  # the brake torque from the demand through the chamber lag (brake_risk's fit), from
  # mass_settle_time (s) after an application of at least mass_min_demand, at a deceleration of at
  # least mass_min_decel (m/s²) beyond the coasting one, from the measured (unfiltered) a_x. The
  # chamber must have settled (0.85 s ≈ valve delay + 3 × chamber time constant): read on the
  # rising ramp, a full-treadle stop gave a 16.5 t trailer as 25 t. Reported on /jackknife/warning (the
  # trailer's share); the model keeps its configured vehicle. Its σ never falls below
  # mass_model_std_fraction × the mass: the brakes' torque (type, temperature, speed) is not known
  # better, and that error does not average out (with ECBS-disc brakes on the tractor the drum fit
  # read a 16.5 t trailer as up to 32 t).
  mass: true
  mass_initial_std_fraction: 0.3
  mass_measurement_std_fraction: 0.15
  mass_model_std_fraction: 0.25
  mass_min_demand: 0.1
  mass_settle_time: 0.85
  mass_max_slip: 0.03
  mass_min_decel: 0.5
