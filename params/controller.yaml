# The controller node: ros2 run blimp_snn_ros controller --ros-args --params-file params/controller.yaml
controller:
  ros__parameters:
    mode: pid                # pid | pd | snn_pd | pd_snn_i | snn_full
    pd_file: ""              # PD net (JSON); "" = shipped: snn_pd_lif.json (snn_pd), snn_full_pd_lif.json (snn_full)
    i_file: ""               # integral net (JSON); "" = shipped: pd_snn_i_rlif.json (pd_snn_i), snn_full_i_rlif.json (snn_full)
    gains_file: ""           # PID gains YAML; "" = shipped params/pid.yaml (its dt_s sets the rate)
    stale_timeout_s: 0.25    # a range older than this gives 0 V, s
    reset_after_s: 1.0       # a fault at least this long resets the controller, s
    min_range_m: 0.1         # readings (and setpoints) outside [min, max] are invalid, m
    max_range_m: 12.0
