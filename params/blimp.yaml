# Simulated indoor blimp, altitude axis only. SI units; each key names its unit.
# Read by blimp_snn_core.plants.load_blimp_params; docs/plant.md explains each value
# and docs/calibrate_plant.py reproduces the calibration figures.
actuator:
  thrust_max_n: 0.3              # both rotors at 3.3 V, vertical, N
  thrust_exponent: 1.5           # F = F_max (V/3.3)^n, between linear and the ideal ~V^2
  motor_time_constant_s: 0.15    # spin-up/down lag of the coreless motors, s
  servo_reversal_time_s: 0.5     # servo's 180-degree turn (thrust zero meanwhile), s
  deadzone_v: 0.1                # |u| < 0.1 V gives no thrust (PWM resolution), V
  u_max_v: 3.3                   # command saturation, V
dynamics:
  mass_kg: 0.25                  # hardware 140 g + envelope + helium (= air displaced), kg
  added_mass_kg: 0.25            # air moved with the envelope (broadside ellipsoid), kg
  drag_linear_n_per_mps: 0.01    # c1: slow-speed damping, N/(m/s)
  drag_quadratic_n_per_mps2: 0.1 # c2 = rho Cd A / 2 (Cd 0.5, A 0.33 m^2), N/(m/s)^2
  air_current_sigma_n: 0.002     # std of the random draft force (Ornstein-Uhlenbeck), N
  air_current_tau_s: 2.0         # its correlation time, s
  floor_m: 0.0                   # altitude of the floor, m
  ceiling_m: 3.0                 # indoor ceiling, m (null: none)
  substep_s: 0.01                # integration step inside each 0.1 s control period, s
lidar:
  noise_sigma_m: 0.01            # Gaussian noise, m
  resolution_m: 0.01             # TFmini S reports whole centimetres, m
  min_range_m: 0.1               # blind zone: closer readings clip to this, m
  max_range_m: 12.0              # readings beyond clip to this, m
  delay_samples: 0               # extra control samples of sensor delay
buoyancy:
  default: negative
  presets:
    neutral:
      net_buoyancy_g: 0.0        # trimmed neutral, grams-force (positive lifts)
    negative:
      net_buoyancy_g: -5.0       # ballast added: net weight 5 g (0.049 N down)
