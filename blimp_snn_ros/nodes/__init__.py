"""The rclpy nodes, one per module, each thin: declare parameters, wire topics, call the core.

``lidar`` (TFmini S), ``controller``, ``motor``, ``sim``, ``setpoint``, ``recorder`` are
console scripts (setup.cfg); ``replay`` is the node ``blimp-snn replay`` creates. Shared
node plumbing (QoS from the contract, parameters, diagnostics, main) is
:mod:`blimp_snn_ros.common`; a signal while a node's script still imports is
:mod:`blimp_snn_ros.startup`'s (exit 0, quietly).
"""
