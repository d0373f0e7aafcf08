"""blimp_snn_core: the ROS-free core of blimp-snn.

Spiking networks, reference PID, plant models, losses and analysis. Nothing in this
package imports rclpy; the onboard controller path (``blimp_snn_core.controllers``)
imports numpy only, never torch or numba.

Units: SI throughout (metres, seconds, volts). The motor command ``u`` is in volts,
saturated at +-3.3 V. The paper's reference gains are quoted in "motor units"
(1 unit = 0.33 V); they are converted once, in :mod:`blimp_snn_core.units`.
"""

__version__ = "0.1.0"
