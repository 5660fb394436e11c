# Manoeuvres without braking (spec section 9) and the false-alarm case.
scenarios:
  - name: dlc-curve
    description: double lane change inside the 152.4 m curve at 68 km/h, mu 0.55, no braking
    vehicle: half_gvw
    road:
      segments: [{length: 40.0}, {length: 45.0, radius: 152.4, spiral: true}, {length: 400.0, radius: 152.4}]
      mu: 0.55
      lane_change: {start: 130.0, length: 60.0, amplitude: 1.4}   # 1.4 m out and back (road.LateralOffset)
    speed_kph: 68.0
    speed_mode: hold
    steering: {mode: lane}
    # The run must outlast the manoeuvre: an outcome is only what happened by the end of the run.
    # The Monte-Carlo lane changes (detection study) end up to 230 m down the road, 13.5 s at the
    # slowest entry speed; 20 s leaves the rig 6 s to settle or to lose control. At 10 s (before
    # 2026-12-18) a third of those runs ended mid-swing and were called stable.
    duration: 20.0
  # The source's lane change is "abrupt": its phase plot leaves the ±8° box and comes back without a
  # jackknife. A driver previewing 1.5 s ahead smooths the 1.4 m change away (dlc-curve peaks near
  # 6°). A quick, firm driver (preview 1.0 s, steering gain 3.5: the gap closes over a quarter of
  # the preview distance) takes it late and hard and leaves the box, then holds the rig. A quick
  # but soft driver cannot: below a preview of about 1.2 s at gain 1 the preview loop on this rig
  # is unstable, its swing grows after the lane change and the tractor spins out (this run until
  # 2026-12-18, at preview 0.4 s). docs/studies.md, "A driver who closes the loop".
  - name: dlc-curve-abrupt
    description: the dlc-curve lane change taken late and hard (driver preview 1.0 s, gain 3.5), leaves the box and recovers
    vehicle: half_gvw
    road:
      segments: [{length: 40.0}, {length: 45.0, radius: 152.4, spiral: true}, {length: 400.0, radius: 152.4}]
      mu: 0.55
      lane_change: {start: 130.0, length: 60.0, amplitude: 1.4}
    speed_kph: 68.0
    speed_mode: hold
    steering: {mode: lane}
    driver: {preview_time: 1.0, steer_gain: 3.5}
    duration: 20.0
  - name: yard-turn
    description: walking-speed U-turn on a 14 m radius, large but controlled articulation
    vehicle: half_gvw
    road:
      segments: [{length: 15.0}, {length: 44.0, radius: 14.0}, {length: 40.0}]
      mu: 0.9
      lane_width: 6.0
    speed_kph: 5.0
    # A 14 m turn needs ~570 deg of hand wheel (road-wheel steer ~ wheelbase/R times the 25:1
    # ratio); the +-240 deg of the highway tests is an emergency-steering limit, not the lock.
    driver: {handwheel_limit_deg: 900.0, handwheel_rate_limit_deg_s: 360.0}
    speed_mode: hold
    steering: {mode: lane}
    duration: 60.0
  # Steady runs for the observer's sensor-fault tests (test/test_observer_faults.py): a straight
  # cruise and a steady curve, no braking.
  - name: cruise-straight
    description: straight road at 72 km/h held, dry, no steering or braking (sensor-fault base run)
    vehicle: half_gvw
    road:
      segments: [{length: 1000.0}]
      mu: 0.9
    speed_kph: 72.0
    speed_mode: hold
    steering: {mode: lane}
    duration: 30.0
  - name: curve-steady
    description: steady 152.4 m left curve at 70 km/h held, mu 0.55, no braking (sensor-fault base run)
    vehicle: half_gvw
    road:
      segments: [{length: 20.0}, {length: 45.0, radius: 152.4, spiral: true}, {length: 700.0, radius: 152.4}]
      mu: 0.55
    speed_kph: 70.0
    speed_mode: hold
    steering: {mode: lane}
    duration: 30.0
