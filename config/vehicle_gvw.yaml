# Fully laden configuration (assumption; Dunn 2003 tests half GVW and empty only): the half-GVW rig
# with payload added up to the US federal gross limit of 80 000 lb = 36 287 kg (23 CFR 658.17(b)).
# Mass, CG, yaw inertia, static loads and the lumped cornering stiffnesses are derived in code
# (jackknife_ros.vehicle.params.add_payload); nothing below is a hand-computed result.
name: gvw
description: Half-GVW rig plus 10 991 kg of freight, loaded to 80 000 lb gross.
derive_from: vehicle_half_gvw.yaml
# Point masses, kg, at m behind the kingpin. 36 287 kg - 25 296 kg (half GVW) = 10 991 kg, in two
# equal lots placed so that each tandem carries about the federal 34 000 lb tandem limit
# (23 CFR 658.17(c)): a legally distributed load, not one loaded to the rear doors. Positions are an
# assumption; test_vehicle_gvw checks the resulting axle loads.
add_payload:
  - {mass: 5495.5, x_behind_kingpin: 2.0}
  - {mass: 5495.5, x_behind_kingpin: 7.0}
heights:
  # m. Assumption: the added freight sits as high as the half-GVW blocks do. Spec 1.3's 1.25 m empty
  # and 1.60 m half-GVW CG heights put the blocks' centre at 1.85 m; adding 10 991 kg there raises the
  # 27 475 kg trailer's CG to 1.70 m.
  cg_trailer: 1.70
