"""Recorded runs, ROS-free: the topic contract, MCAP I/O, flights, analysis, scenarios, replay.

Everything here reads and writes ROS 2 MCAP with the ``mcap`` and ``mcap-ros2-support``
libraries, never rclpy, so a workstation (or CI) without ROS analyses, checks, plans the
replay of and trains from the blimp's recordings. The ROS side (``blimp_snn_ros``) uses
these modules; they never use it.

- :mod:`.contract`: the topic table (names, types, QoS, units, endpoints);
- :mod:`.bag`: MCAP writing and damage-tolerant reading in rosbag2's conventions;
- :mod:`.flights`: a recording as series on the control tick; datasets from flights;
- :mod:`.analyze`: step-response figures (``blimp-snn analyze``; ``sim`` and ``check`` score
  with the same :func:`.analyze.score`), open-loop re-evaluation;
- :mod:`.scenario`: ``params/scenario.yaml`` and the pass/fail of a run against it;
- :mod:`.replay`: reading a run for replay, its event timing and QoS.
"""
