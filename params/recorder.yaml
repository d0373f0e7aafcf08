# MCAP recorder (blimp_snn_ros/nodes/recorder.py). Use with:
#   recorder --ros-args --params-file params/recorder.yaml
# All parameters are read-only: restart the recorder to change them.
recorder:
  ros__parameters:
    path: runs/run-%Y%m%d-%H%M%S.mcap   # strftime fields filled in at start; folders created
    topics:                    # the topic contract (blimp_snn_core/records/contract.py)
      - range
      - altitude_setpoint
      - motor_command
      - controller/error
      - controller/p
      - controller/i
      - controller/d
      - controller/snn_pd
      - controller/snn_i
      - actuator_state
      - sim/altitude           # the simulator's true altitude (no publisher on the blimp)
      - /diagnostics
    discover: false            # true: also record every topic that appears (polled at 1 Hz)
    flush_period_s: 0.5        # chunks close at least this often: a hard kill loses <~0.75 s
    chunk_size: 262144         # bytes; a chunk also closes when it grows past this
    compression: none          # none, lz4 or zstd (none: least CPU on the Pi Zero 2 W)
    fsync: false               # true: fsync every flush, so a power cut loses <~0.75 s too
    overwrite: false           # false: refuse to replace an existing file
