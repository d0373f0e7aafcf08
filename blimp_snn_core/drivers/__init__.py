"""Hardware drivers without ROS: the TFmini S frame parser and the sysfs PWM/GPIO backend.

The ``lidar`` and ``motor`` nodes wrap them; tests drive them with bytes and a fake sysfs
tree, and the ``sim`` node reuses the TFmini's validity rules for its simulated readings.
"""
