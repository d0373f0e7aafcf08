"""blimp_snn_ros: the rclpy layer over :mod:`blimp_snn_core`.

``nodes/`` holds one thin Node per file (lidar driver, controller, motor driver, simulator,
setpoint, recorder, replay); ``graph/`` conducts graphs of node processes (``blimp-snn
sim``, ``check --live``, ``replay``); ``cli.py`` is the ``blimp-snn`` command table. The
ROS package that colcon builds from this repository is also called ``blimp_snn_ros`` and
installs both Python packages. docs/architecture.md has the layout and its import rules.
"""

from blimp_snn_ros import startup as _startup

_startup.arm()  # (our console scripts only: a signal while they import exits quietly)
