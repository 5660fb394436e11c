# Brake-in-turn matrix of Dunn 2003 Ch. 4 (spec section 9): 152.4 m (500 ft) left curve, 3.66 m lane,
# flat road, the driver follows the lane centre and coasts (no throttle). 48 runs:
# 2 loads x 2 surfaces x 3 ABS states x 2 tractor brake systems x 2 treadle applications.
# Phase I (abson, absoff): brakes 1.0 s after the initial steering input (hand wheel past 5 deg).
# Phase II (tractoroff): brakes when the rig reaches 95 % of the peak lateral acceleration it reaches
# in the same run without brakes (simulated first, same seed).
matrices:
  - template: bit-{load}-{mu}-{abs}-{brakes}-{treadle}
    description: '{load}, {mu}, {abs}, {brakes}, {treadle} in the 152.4 m curve'
    base:
      road:
        segments: [{length: 40.0}, {length: 45.0, radius: 152.4, spiral: true}, {length: 500.0, radius: 152.4}]
        lane_width: 3.66
        mu_variation: 0.03
      speed_mode: coast
      steering: {mode: lane}
      braking: {treadle_psi: 100, ramp_s: 0.3, trigger: after_steer, value: 1.0}
      duration: 20.0
    axes:
      load:
        empty: {vehicle: empty, text: empty trailer}
        half: {vehicle: half_gvw, text: half-GVW trailer}
      mu:
        mu030: {road.mu: 0.30, text: snow-ice (mu 0.30)}
        mu055: {road.mu: 0.55, text: wet (mu 0.55)}
      abs:
        abson: {abs: {tractor: 'on', trailer: 'on'}, text: both ABS on}
        absoff: {abs: {tractor: 'off', trailer: 'off'}, text: both ABS off}
        tractoroff: {abs: {tractor: 'off', trailer: 'on'}, braking.trigger: peak_lateral_accel, braking.value: 0.95,
                     text: tractor ABS failed (Phase II)}
      brakes:
        drum: {brakes: air_drum, text: air-drum tractor}
        disc: {brakes: ecbs_disc, text: ECBS-disc tractor}
      treadle:
        full: {braking.treadle_psi: 100, braking.ramp_s: 0.3, text: full treadle}
        half: {braking.treadle_psi: 50, braking.ramp_s: 0.5, text: half treadle}
    overrides:   # entry speeds: 90 % of the drive-through lateral acceleration (Table 4.2)
      - {when: {mu: mu030, load: empty}, set: {speed_kph: 64.5}}
      - {when: {mu: mu055, load: empty}, set: {speed_kph: 77.8}}
      - {when: {mu: mu030, load: half}, set: {speed_kph: 62.6}}
      - {when: {mu: mu055, load: half}, set: {speed_kph: 73.0}}
