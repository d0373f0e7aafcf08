"""The topic contract, written once: every topic's name, message type, QoS, unit and endpoints.

Everything that publishes, subscribes, records, replays, reads or waits for a topic takes it
from :data:`TOPICS`: the nodes and the recorder (through ``blimp_snn_ros.common``, which
turns :class:`Qos` into rclpy profiles), the graph conductor (which endpoints make a matched
loop), the flight reader and the replay planner. Plain strings and numbers only, so the
table is importable without ROS.

================== ================================ ============================ =========
topic              type                             QoS                          unit
================== ================================ ============================ =========
range              sensor_msgs/msg/Range            sensor data (best effort, 5) m
altitude_setpoint  std_msgs/msg/Float64             reliable, transient local, 1 m
motor_command      std_msgs/msg/Float64             reliable, 10                 V
controller/error   std_msgs/msg/Float64             reliable, 10                 m
controller/<term>  std_msgs/msg/Float64             reliable, 10                 V
actuator_state     sensor_msgs/msg/JointState       reliable, 10                 rad, V
sim/altitude       geometry_msgs/msg/PointStamped   reliable, 10                 m
/clock             rosgraph_msgs/msg/Clock          reliable, 10                 s
/diagnostics       diagnostic_msgs/msg/DiagnosticArray reliable, 10
================== ================================ ============================ =========

``<term>`` is one of the controller's contributions (:data:`TERMS`). Names are relative
(a namespace or remap moves them all) except ``/clock`` and ``/diagnostics``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from blimp_snn_core.controllers import MODES

__all__ = ["MODES", "TERMS", "TOPICS", "Qos", "Topic"]

TERMS: tuple[str, ...] = ("p", "i", "d", "snn_pd", "snn_i")
"""The controller's contributions, each on ``controller/<term>`` (pid: p, i, d; ...)."""


@dataclass(frozen=True)
class Qos:
    """A QoS as plain values (rosbag2's spelling), turned into rclpy's by the ROS layer."""

    reliability: str
    """``reliable`` or ``best_effort``."""
    durability: str
    """``volatile`` or ``transient_local``."""
    depth: int

    def as_dict(self) -> dict[str, str | int]:
        return {"reliability": self.reliability, "durability": self.durability,
                "depth": self.depth}  # fmt: skip


SENSOR = Qos("best_effort", "volatile", 5)
"""A late range reading is worthless: never wait for it (rclpy's sensor-data profile)."""
RELIABLE = Qos("reliable", "volatile", 10)
LATCHED = Qos("reliable", "transient_local", 1)
"""A controller that starts late still gets the current setpoint."""

ALL_NODES = ("lidar", "controller", "motor", "sim", "setpoint", "recorder")


@dataclass(frozen=True)
class Topic:
    """One row of the contract."""

    name: str
    type: str
    """``pkg/msg/Type``."""
    qos: Qos
    unit: str
    publishers: tuple[str, ...]
    """Nodes that publish it (node names as the console scripts start them)."""
    subscribers: tuple[str, ...]
    """Nodes that subscribe to it (the recorder for every recorded topic)."""
    loop: bool = False
    """Part of the closed loop: the conductor waits until it is matched before unpausing."""

    @property
    def key(self) -> str:
        """The name without a leading slash (how flights and recordings index topics)."""
        return self.name.lstrip("/")

    @property
    def recorded(self) -> bool:
        return "recorder" in self.subscribers


FLOAT64 = "std_msgs/msg/Float64"
TOPICS: tuple[Topic, ...] = (
    Topic("range", "sensor_msgs/msg/Range", SENSOR, "m", ("lidar", "sim"),
          ("controller", "recorder"), loop=True),
    Topic("altitude_setpoint", FLOAT64, LATCHED, "m", ("setpoint",), ("controller", "recorder"),
          loop=True),
    Topic("motor_command", FLOAT64, RELIABLE, "V", ("controller",), ("motor", "recorder"),
          loop=True),
    Topic("controller/error", FLOAT64, RELIABLE, "m", ("controller",), ("recorder",)),
    *(Topic(f"controller/{t}", FLOAT64, RELIABLE, "V", ("controller",), ("recorder",))
      for t in TERMS),
    Topic("actuator_state", "sensor_msgs/msg/JointState", RELIABLE, "rad, V", ("motor",),
          ("sim", "recorder"), loop=True),
    Topic("sim/altitude", "geometry_msgs/msg/PointStamped", RELIABLE, "m", ("sim",),
          ("recorder",)),
    Topic("/clock", "rosgraph_msgs/msg/Clock", RELIABLE, "s", ("sim",), ()),
    Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", RELIABLE, "", ALL_NODES,
          ("recorder",)),
)  # fmt: skip
BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}

RANGE, SETPOINT, COMMAND, ERROR = "range", "altitude_setpoint", "motor_command", "controller/error"
ACTUATOR, SIM_ALTITUDE = "actuator_state", "sim/altitude"
CLOCK, DIAGNOSTICS = "/clock", "/diagnostics"


def term_topic(term: str) -> str:
    """``controller/<term>``."""
    return f"controller/{term}"


RECORDED: tuple[str, ...] = tuple(t.name for t in TOPICS if t.recorded)
"""What the recorder subscribes to by default (params/recorder.yaml lists the same)."""
SERVO_JOINT, MOTOR_JOINT = "servo", "motor"
"""actuator_state joints: servo position in rad (0 up, pi down); motor effort in V (>= 0)."""
LIDAR_FRAME = "lidar_link"


def lookup(name: str) -> Topic | None:
    """The contract row of ``name`` (leading slash optional, a namespace prefix allowed)."""
    key = name.lstrip("/")
    for t in TOPICS:
        if key == t.key or key.endswith("/" + t.key):
            return t
    return None


def loop_endpoints(nodes: Iterable[str]) -> tuple[dict[str, int], dict[str, int]]:
    """(publishers, subscribers) a matched loop of ``nodes`` shows on each loop topic.

    What the conductor waits for before it unpauses the simulator: each count is the number
    of ``nodes`` the contract lists as that topic's publishers or subscribers.
    """
    have = set(nodes)
    pubs = {t.name: len(have.intersection(t.publishers)) for t in TOPICS if t.loop}
    subs = {t.name: len(have.intersection(t.subscribers)) for t in TOPICS if t.loop}
    return pubs, subs
