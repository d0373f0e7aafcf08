# Reference PID of the paper, eq. (4), as tuned on the real blimp (authors' code).
# Read by blimp_snn_core.pid.load_pid_gains, which converts to volts via units.py.
#
# units: motor  -> kp, ki, kd, i_clamp and u_max below are in motor units
#                  (1 unit = 0.33 V): kp unit/m, ki unit/(m s), kd unit s/m,
#                  i_clamp and u_max in units.
# units: volts  -> the same fields in V/m, V/(m s), V s/m, V, V.
units: motor
kp: 9.0            # 2.97 V/m
ki: 0.75           # 0.2475 V/(m s)
kd: 14.0           # 4.62 V s/m
dt_s: 0.1          # sample period T, s (10 Hz control loop)
i_clamp: 10.0      # integral term bounded to +-10 units = +-3.3 V
u_max: 10.0        # output saturated to +-10 units = +-3.3 V
derivative_window: 1   # 1: eq. (4) exactly; 2: mean of the last two differences
