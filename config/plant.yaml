# Parameters of the simulated truck that the observer never sees. All are assumptions (spec 1.3
# lists the ones the source gives); each line says where the number comes from. Declared (unit,
# bounds, default = the value here, a test checks it) in sim_nodes.plant.config.PlantConfig.
relaxation_long: 0.3     # m. Truck tire longitudinal relaxation length, typical 0.2-0.4 m.
relaxation_lat: 0.6      # m. Truck tire lateral relaxation length, typical 0.5-1.0 m (11R22.5).
rolling_resistance: 0.006  # Radial truck tires on asphalt, 0.005-0.007.
aero_drag_coeff: 3.6     # kg/m = 0.5 * 1.2 kg/m^3 * Cd 0.6 * A 10 m^2 (van trailer rig).
# Longitudinal force curve mu_x(slip)/mu = sin(C atan(B s - E (B s - atan(B s)))).
# B = 8.2, C = 1.65, E = 0: peak at 17 % slip, 68 % of the peak when locked (wet/snow truck tire).
long_B: 8.2
long_C: 1.65
long_E: 0.0
# How the lateral curve changes with road friction: Fy(alpha; mu) = (mu/mu_ref) F(alpha (mu_ref/mu)^p).
# p = 1 is the Magic Formula's friction factor (peak force scales with mu, cornering stiffness is kept,
# the peak moves to smaller slip angles: Pacejka, Tyre and Vehicle Dynamics, 3rd ed., §4.3.2);
# p = 0 is the source's eq. 5.90. This is the simulated truck's tire; the observer's assumption is
# its own setting (observer.yaml model.friction_slip_exponent, also 1 since it was chosen on the
# brake-in-turn results; with 0 there, its model would be wrong about cornering stiffness by ~3x
# on snow-ice).
friction_slip_exponent: 1.0
dt: 0.001                # s, RK4 step
driver_period: 0.01      # s, driver and sensor sampling (100 Hz)
# Body outline, for detecting when a jackknife would make tractor and trailer touch.
cab_back_ahead_of_kingpin: 1.9
cab_half_width: 1.25
cab_length: 2.6
trailer_front_overhang: 0.91   # 36 in kingpin set-back
trailer_half_width: 1.30
trailer_length: 16.15          # 53 ft
min_speed: 0.5           # m/s: a run ends as "stopped" below this speed once braking began
