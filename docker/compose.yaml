# The closed-loop simulation test in containers, one service per node:
#
#   docker compose -f docker/compose.yaml up --abort-on-container-exit --exit-code-from check
#
# (add --build after changing the sources: `up` builds the image only when it is missing)
# The scenario and its thresholds are params/scenario.yaml (the ONE definition; the native
# twin, tests/test_scenario.py, runs these same commands). Every node gets its own params
# file, then the scenario's, from the package's share dir in the image. The sim starts
# paused; `check` waits until every node is up and matched, unpauses it, waits for the
# schedule's end and for the MCAP to cover it, scores it and exits 0 (pass) or 1 (failed
# thresholds, listed). Its exit ends the run (--abort-on-container-exit); compose then
# stops the nodes with SIGINT and the recorder finalises /runs/scenario.mcap in the volume.
#
# The onboard image is enough: the check needs numpy, mcap and rclpy only.
name: blimp-snn-scenario

x-node: &node
  image: blimp-snn:onboard
  build:
    context: ..
    dockerfile: docker/Dockerfile
    target: onboard
  environment:
    ROS_DOMAIN_ID: "87"                # this test's own domain: nothing else on the LAN joins
    FASTDDS_BUILTIN_TRANSPORTS: UDPv4  # shared memory does not cross containers
  volumes:
    - runs:/runs
  stop_signal: SIGINT                  # the nodes' clean exit: zero thrust, finalised MCAP
  stop_grace_period: 15s

services:
  sim:
    <<: *node
    command: [sim, --ros-args,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/sim.yaml,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/scenario.yaml]
  setpoint:
    <<: *node
    command: [setpoint, --ros-args,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/setpoint.yaml,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/scenario.yaml,
              -p, "use_sim_time:=true"]
  controller:
    <<: *node
    command: [controller, --ros-args,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/controller.yaml,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/scenario.yaml,
              -p, "use_sim_time:=true"]
  motor:
    <<: *node
    command: [motor, --ros-args,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/motor.yaml,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/scenario.yaml,
              -p, "use_sim_time:=true"]
  recorder:
    <<: *node
    command: [recorder, --ros-args,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/recorder.yaml,
              --params-file, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/scenario.yaml,
              -p, "use_sim_time:=true", -p, "path:=/runs/scenario.mcap"]
  check:
    <<: *node
    command: [blimp-snn, check, /runs/scenario.mcap, --live,
              --scenario, /ws/install/blimp_snn_ros/share/blimp_snn_ros/params/scenario.yaml,
              --json, /runs/scenario_check.json]

volumes:
  runs:
