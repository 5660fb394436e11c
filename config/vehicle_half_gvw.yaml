# Tractor-semitrailer at half gross vehicle weight (Dunn 2003, Table 5.2), SI units.
# Distances a, b1, b2, c are measured from the steer axle; d, f1, f2 from the kingpin.
name: half_gvw
description: 6x4 tractor with 53-ft van trailer, five 1928 kg concrete blocks as payload.
m1: 8812.0        # kg, tractor mass
m2: 16484.0       # kg, semitrailer mass
J1: 46100.0       # kg m^2, tractor yaw inertia about its CG
J2: 452010.0      # kg m^2, semitrailer yaw inertia about its CG
a: 2.062          # m, steer axle -> tractor CG
b1: 4.126         # m, steer axle -> lead drive axle
b2: 5.452         # m, steer axle -> trailing drive axle. Table 5.2 prints 4.452; 5.452 is what the
                  #    source's friction block, 3-axle lumping and static loads all imply (spec 1.1).
c: 4.601          # m, steer axle -> kingpin
d: 7.483          # m, kingpin -> trailer CG
f1: 10.599        # m, kingpin -> lead trailer axle
f2: 11.887        # m, kingpin -> trailing trailer axle
C1: 3.8193e5      # N/rad, steer axle lumped cornering stiffness
C2: 3.6669e5      # N/rad, lead drive axle
C3: 3.6669e5      # N/rad, trailing drive axle
C4: 4.4072e5      # N/rad, lead trailer axle
C5: 4.4072e5      # N/rad, trailing trailer axle
static_loads:     # N, read off the source's Chapter 6 run annotations; they balance within 0.3 %
  # steer, lead drive, trailing drive, lead trailer, trailing trailer
  axles: [51273.0, 44748.0, 44748.0, 53802.0, 53802.0]
  kingpin: 54104.0
tires:            # spec 1.3 (assumptions): 11R22.5 tires, singles on the steer axle, duals elsewhere
  rolling_radius: 0.51
  hub_inertia_single: 11.0
  hub_inertia_dual: 22.0
  track_steer: 2.0
  track_dual: 1.85
  tires_per_axle: [2, 4, 4, 4, 4]
heights:          # m above ground (spec 1.3, assumptions)
  cg_tractor: 1.10
  cg_trailer: 1.60
  kingpin: 1.20
steering:
  ratio: 25.0               # hand wheel : road wheel (source)
  handwheel_limit_deg: 240  # emergency hand-wheel limit (source)
