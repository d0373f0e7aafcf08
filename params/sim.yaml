# The simulated blimp: ros2 run blimp_snn_ros sim --ros-args --params-file params/sim.yaml
# (run the other nodes with -p use_sim_time:=true).
sim:
  ros__parameters:
    params_file: ""          # blimp constants; "" = shipped params/blimp.yaml
    buoyancy: ""             # preset of the blimp file; "" = its buoyancy.default (run time)
    buoyancy_trim_n: 0.0     # added buoyancy force, N, up + (run time)
    disturbance_n: 0.0       # extra vertical force, N, up + (run time)
    real_time_factor: 1.0    # simulated s per wall s (run time)
    paused: false            # hold the clock (run time)
    step_s: 0.01             # physics and /clock step, s
    range_rate_hz: 50.0      # lidar rate, Hz
    initial_altitude_m: 0.5  # start at rest here, m
    seed: 0                  # sensor and air-current noise
    actuator_timeout_s: 0.5  # actuator_state older than this (sim s) -> 0 V effort
    lockstep: false          # hold each control tick until its command and actuator state arrive
    # control_period_s: lockstep tick, s; unset = dt_s of params/pid.yaml (its one definition)
    lockstep_timeout_s: 1.0  # wall s a held tick waits before it runs anyway (counted, WARN)
