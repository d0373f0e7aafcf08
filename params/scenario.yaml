# The closed-loop scenario of the compose test (docker/compose.yaml) and of its native twin
# (tests/test_scenario.py): ONE definition of the run and of its pass/fail thresholds.
#
# It is a ROS 2 parameter file: every node service gets it as a second --params-file after
# its own params/<node>.yaml, so the values below override the defaults there. The `check`
# section is read by `blimp-snn check` (blimp_snn_ros/graph/check.py), not by a node; rcl accepts it
# because it is shaped like one node's parameters. The nodes of the scenario are the
# sections other than `check`; `blimp-snn check --live` waits for every one of them.
#
# The run: the negatively buoyant blimp starts at 0.5 m, holds it, climbs to 1.0 m, descends
# to 0.6 m; each setpoint held 30 s of simulated time at 5x real time (90 s simulated, ~25 s
# of wall time with start-up). Why 5x and not `blimp-snn sim`'s 10x: on the 2-core build
# machine beside a training job, 10x starved the loop (ticks 10-20 % late, watchdog gaps) and
# the PID itself overshot by up to 0.33 m and oscillated +-0.3 m: 5 of 8 runs failed
# limits like these (35 s holds); at 5x it passed 4 of 4 with the margins below.
sim:
  ros__parameters:
    real_time_factor: 5.0        # simulated s per wall s; the check's timeouts scale with it
    paused: true                 # `blimp-snn check --live` unpauses once every node is matched
    buoyancy: negative           # the default blimp: it sinks without thrust
    initial_altitude_m: 0.5      # = the first setpoint: the first segment is a hold
    seed: 0                      # sensor and air-current noise
setpoint:
  ros__parameters:
    schedule: steps
    levels: [0.5, 1.0, 0.6]      # m: a hold, a 0.5 m step up, a 0.4 m step down
    hold_s: 30.0                 # s per setpoint (simulated); pid settles in 7-8 s
    repeat: false                # hold 0.6 m after the end; the check cuts at 90 s
controller:
  ros__parameters:
    mode: snn_full               # pid | snn_full; the check requires the recording to show
                                 # this mode (no silent fallback). snn_full: the shipped
                                 # spiking pair, what the product flies (issue 9)
motor:
  ros__parameters:
    backend: sim                 # publishes actuator_state for the sim node
recorder:
  ros__parameters:
    overwrite: true              # compose reuses its volume: replace the last run's file
check:
  ros__parameters:
    band_m: 0.10                 # settling band, m: the limit cycle is +-3-7 cm with pid
                                 # and +-6-7 cm with snn_full (run 65's pair; run 6's was
                                 # +-6-10 cm and needed 0.15)
    # Limits, each applied to EVERY segment of the run (not to the mean).
    # Figures: worst of 4 pid runs at 5x on the loaded build machine, and of 2 snn_full runs
    # (run 65's pair, the shipped one, on the build machine, 2026-12-17; run 47's pair before
    # it: 10-11 cm overshoot, 2.0-2.1 s rise, 2.5-4.3 s settling, 3 cm ss, +-3-4 cm). The limits are those of a
    # graph that flies the steps; whether the controller meets the product's targets is
    # `blimp-snn validate`'s job.
    thresholds:
      max_rise_time_s: 6.0       # 10-90 % rise, s; pid 1.9-3.6, snn_full 1.9-2.0 s
      max_overshoot_m: 0.30      # m; pid 0.12-0.16 (paper's real blimp: 0.14 up, 0.20 down);
                                 # snn_full 0.07 (validate: 16 / 15 cm on 1 m steps)
      max_settling_time_s: 20.0  # into +-band_m, s, of the 30 s hold; pid 6.8-8.2, snn_full
                                 # 2.3-2.4 s; a step outside the band at its end fails
      max_ss_error_m: 0.15       # mean |e| over each segment's last 10 s, m; pid 0.04-0.09,
                                 # snn_full 0.05 (the first hold, its integral from empty);
                                 # a blimp resting on the floor gives 0.5
      max_oscillation_m: 0.15    # half peak-to-peak of e over the last 10 s, m; pid 0.03-0.07,
                                 # snn_full 0.06-0.07
    start_timeout_s: 90.0        # --live: wall s for every node to be up and matched
    finish_timeout_s: 60.0       # --live: wall s for the recording to cover the run, after
                                 # the schedule's end plus 3x its nominal wall time
