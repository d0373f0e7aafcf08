"""blimp_snn_ros: the rclpy nodes that wrap :mod:`blimp_snn_core`.

Lidar driver, controller (mode by parameter), motor driver, simulator, setpoint and
recorder nodes live here, each a thin node over a core object. The ROS package that
colcon builds from this repository is also called ``blimp_snn_ros`` and installs both
Python packages.
"""
