# Setpoint schedules: ros2 run blimp_snn_ros setpoint --ros-args --params-file params/setpoint.yaml
setpoint:
  ros__parameters:
    schedule: steps          # steps | random | file
    levels: [0.5, 1.0, 1.5]  # steps: heights, m (floats)
    hold_s: 70.0             # steps: hold per height, s
    duration_s: 300.0        # random: length, s
    seed: 0                  # random: seed
    file: ""                 # file: YAML with steps: [{altitude_m, hold_s}, ...]
    repeat: false            # restart at the end instead of holding the last height
