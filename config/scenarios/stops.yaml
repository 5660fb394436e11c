# Straight-line stops from 60 km/h on a dry road (mu 0.9), full treadle at t = 1 s, air-drum brakes.
matrices:
  - template: stop60-{load}-{abs}
    description: 'straight-line full-treadle stop from 60 km/h on a dry road, {load}, {abs}'
    base:
      road: {segments: [{length: 600.0}], mu: 0.9, lane_width: 3.66}
      speed_kph: 60.0
      speed_mode: coast
      steering: {mode: lane}
      braking: {treadle_psi: 100, ramp_s: 0.3, trigger: time, value: 1.0}
      duration: 12.0
    axes:
      load:
        empty: {vehicle: empty, text: empty trailer}
        half: {vehicle: half_gvw, text: half-GVW trailer}
      abs:
        abson: {abs: {tractor: 'on', trailer: 'on'}, text: both ABS on}
        absoff: {abs: {tractor: 'off', trailer: 'off'}, text: both ABS off}
