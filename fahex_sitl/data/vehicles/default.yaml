# Default FA-Hex: Table 1 of Hachem, Roos & Miquel, geometry of docs/vehicle.md §2.
# Units are SI unless the key says otherwise (tilt_deg, azimuth_offset_deg, max_tilt_deg).
name: fahex-default
mass: 0.6656            # kg, m
gravity: 9.81           # m/s^2
inertia: [0.0411, 0.0478, 0.0599]   # kg m^2, diag(I_xx, I_yy, I_zz)
rotors:
  k_t: 3.4e-5           # N s^2, thrust = k_t w^2
  k_q: 3.4e-6           # N m s^2, drag torque = k_q w^2
  omega_min: 0.0        # rad/s
  omega_max: 600.0      # rad/s
  time_constant: [0.02, 0.02, 0.02, 0.02, 0.02, 0.02]   # s, first-order motor lag
geometry:
  arm_length: 0.15      # m, l
  tilt_deg: 20.0        # beta: cant of each rotor about its own arm
  azimuth_offset_deg: 0.0   # arm 1 on +x_B, numbering toward +y_B
  tilt_signs: [1, -1, 1, -1, 1, -1]
  spin: [1, -1, 1, -1, 1, -1]   # +1 counter-clockwise seen from above
aero:
  # Air drag relative to the wind. The paper's model has none; a purely quadratic term keeps the hover
  # linearization identical to Eqs. (13)-(15) (its derivative vanishes at zero airspeed) while wind still pushes.
  drag_linear: 0.0      # N s/m
  drag_quadratic: 0.02  # N s^2/m^2  (5 m/s of wind -> 0.5 N)
payload:
  mass: 0.05            # kg (Sect. 5.1)
  length_min: 0.1       # m
  length_max: 3.0       # m
sensors:
  pos_noise: 0.0        # m
  vel_noise: 0.0        # m/s
  att_noise: 0.0        # rad
  rate_noise: 0.0       # rad/s
limits:
  max_tilt_deg: 30.0
  max_speed_h: 5.0      # m/s
  max_speed_up: 2.0     # m/s
  max_speed_down: 1.0   # m/s
