"""What every blimp-snn node shares: topic names, QoS, parameter declaration, diagnostics, main.

Topic contract (relative names, so a namespace or remap moves them all):

================== ============================ ============================= ==========
topic              type                         QoS                           unit
================== ============================ ============================= ==========
range              sensor_msgs/Range            sensor data (best effort, 5)  m
altitude_setpoint  std_msgs/Float64             reliable, transient local, 1  m
motor_command      std_msgs/Float64             reliable, 10                  V
controller/error   std_msgs/Float64             reliable, 10                  m
controller/<term>  std_msgs/Float64             reliable, 10                  V
actuator_state     sensor_msgs/JointState       reliable, 10                  rad, V
/diagnostics       diagnostic_msgs/DiagnosticArray  reliable, 10
================== ============================ ============================= ==========

``<term>`` is one of the controller's contributions: p, i, d, snn_pd, snn_i.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from blimp_snn_core.errors import BlimpSnnError

RANGE_TOPIC = "range"
SETPOINT_TOPIC = "altitude_setpoint"
COMMAND_TOPIC = "motor_command"
ERROR_TOPIC = "controller/error"
TERM_TOPIC = "controller/{}"
ACTUATOR_TOPIC = "actuator_state"
LIDAR_FRAME = "lidar_link"

SENSOR_QOS: QoSProfile = qos_profile_sensor_data
"""Best effort, keep last 5: a late range reading is worthless, never wait for it."""
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)
SETPOINT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Latched: a controller that starts late still gets the current setpoint."""

OK, WARN, ERROR, STALE = (
    DiagnosticStatus.OK,
    DiagnosticStatus.WARN,
    DiagnosticStatus.ERROR,
    DiagnosticStatus.STALE,
)


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    step: float | None = None,
    read_only: bool = False,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a parameter with a descriptor (description, range, read-only); return its value.

    ``choices`` is written into the description (ROS has no enum constraint); validate it
    in the node's on-set callback.
    """
    desc = description if not choices else f"{description} One of: {', '.join(choices)}."
    d = ParameterDescriptor(description=desc, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, bool):
            raise TypeError("ranges apply to numbers, not booleans")
        if isinstance(default, int):
            d.integer_range = [
                IntegerRange(from_value=int(low), to_value=int(high), step=int(step or 1))
            ]
        else:
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(low), to_value=float(high), step=float(step or 0.0)
                )
            ]
    return node.declare_parameter(name, default, d).value


class Diagnostics:
    """Publishes one DiagnosticStatus on /diagnostics at ``rate_hz`` from a status callback.

    The callback returns ``(level, message, {key: value})``; it is called on the node's
    executor, so it may read the node's counters without locks.
    """

    def __init__(
        self,
        node: Node,
        status: Callable[[], tuple[int, str, dict[str, Any]]],
        *,
        rate_hz: float = 1.0,
        hardware_id: str = "",
    ) -> None:
        self.node, self.status, self.hardware_id = node, status, hardware_id
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.timer = node.create_timer(1.0 / rate_hz, self.publish)

    def publish(self) -> None:
        level, message, values = self.status()
        st = DiagnosticStatus(
            level=level,
            name=f"{self.node.get_name()}",
            message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)


def run(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """The Jazzy main idiom for one node, with clean exits.

    SIGINT and SIGTERM end the spin (rclpy's signal handlers shut the context down) and
    the process exits 0. A :class:`BlimpSnnError` while building the node (bad mode,
    bad controller file, bad parameter) is printed naming the input, exit code 2.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except BlimpSnnError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # A signal can shut the context down while a callback publishes (RCLError):
        # that is the clean exit racing a publish, not a fault, unless ROS is still up.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                try:
                    close()
                except RuntimeError:
                    # The signal already shut the context down, so a last publish in
                    # close() cannot go out (RCLError); anything else is a real fault.
                    if rclpy.ok():
                        raise
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


# Added for the controller / motor / sim / setpoint nodes (names above are unchanged).
CLOCK_TOPIC = "/clock"
SIM_ALTITUDE_TOPIC = "sim/altitude"
"""geometry_msgs/PointStamped, reliable 10: the simulator's true altitude (point.z, m)."""
SERVO_JOINT, MOTOR_JOINT = "servo", "motor"
"""actuator_state joints: servo position in rad (0 up, pi down); motor effort in V (>= 0)."""


def now_s(node: Node) -> float:
    """The node clock (ROS time: simulated when use_sim_time is on) in seconds."""
    return node.get_clock().now().nanoseconds * 1e-9


def refuse(reason: str) -> Any:
    """A failed SetParametersResult with ``reason`` (import-light helper for on-set callbacks)."""
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=False, reason=reason)


def accept() -> Any:
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=True)
