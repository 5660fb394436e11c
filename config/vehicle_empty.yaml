# No-payload configuration (spec 1.2): the half-GVW rig with its five concrete blocks removed.
# Mass, CG, yaw inertia, static loads and the lumped cornering stiffnesses are derived in code
# (jackknife_ros.vehicle.params.remove_payload); nothing below is a hand-computed result.
name: empty
description: Half-GVW rig minus its payload (two 1928 kg blocks at the front, three at the rear).
derive_from: vehicle_half_gvw.yaml
remove_payload:   # point masses, kg, at m behind the kingpin. Positions are an assumption (spec 1.2).
  - {mass: 1928.0, x_behind_kingpin: 2.0}
  - {mass: 1928.0, x_behind_kingpin: 2.0}
  - {mass: 1928.0, x_behind_kingpin: 11.0}
  - {mass: 1928.0, x_behind_kingpin: 11.0}
  - {mass: 1928.0, x_behind_kingpin: 11.0}
heights:
  cg_trailer: 1.25  # m, empty van trailer CG height (spec 1.3, assumption)
