# Linear-range steering checks at 60 km/h on a dry road (spec section 9); open-loop road-wheel steer.
matrices:
  - template: step-{amp}deg
    description: '{amp} deg road-wheel steer step at 60 km/h, brakes off, dry road'
    base:
      vehicle: half_gvw
      road: {segments: [{length: 600.0}], mu: 0.9, lane_width: 50.0}
      speed_kph: 60.0
      speed_mode: hold
      steering: {mode: open_loop, kind: step, start: 1.0}
      duration: 8.0
    axes:
      amp:
        '1': {steering.amplitude_deg: 1.0}
        '2': {steering.amplitude_deg: 2.0}
        '3': {steering.amplitude_deg: 3.0}
        '4': {steering.amplitude_deg: 4.0}
scenarios:
  - name: sine-2deg
    description: 0.5 Hz sine steer, amplitude ramped at 0.75 deg/s to 2 deg
    vehicle: half_gvw
    road: {segments: [{length: 600.0}], mu: 0.9, lane_width: 50.0}
    speed_kph: 60.0
    speed_mode: hold
    steering: {mode: open_loop, kind: sine, amplitude_deg: 2.0, frequency_hz: 0.5, ramp_deg_s: 0.75, start: 1.0}
    duration: 10.0
  - name: ramp-4p5deg
    description: steer ramp to 4.5 deg at 6 deg/s
    vehicle: half_gvw
    road: {segments: [{length: 600.0}], mu: 0.9, lane_width: 50.0}
    speed_kph: 60.0
    speed_mode: hold
    steering: {mode: open_loop, kind: ramp, amplitude_deg: 4.5, ramp_deg_s: 6.0, start: 1.0}
    duration: 8.0
