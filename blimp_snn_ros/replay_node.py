"""The ``replay`` node: publishers for a recording's topics and ``/clock`` (see :mod:`.replay`).

It only wires ROS: the timing and the reading live in :mod:`blimp_snn_ros.replay` and are
tested without ROS. Payloads are published as the recorded CDR bytes (``publish`` takes
``bytes``), so nothing is deserialized on the way.
"""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from blimp_snn_ros.bag import type_name as _type_name
from blimp_snn_ros.replay import CLOCK, Item, ReplayError

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE,
                "best_effort": ReliabilityPolicy.BEST_EFFORT}  # fmt: skip
_DURABILITY = {"transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
               "volatile": DurabilityPolicy.VOLATILE}  # fmt: skip


def qos_profile(q: dict[str, Any]) -> QoSProfile:
    """An rclpy QoSProfile from :func:`blimp_snn_ros.replay.topic_qos`'s plain dict."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(q["depth"]),
        reliability=_RELIABILITY.get(q["reliability"], ReliabilityPolicy.RELIABLE),
        durability=_DURABILITY.get(q["durability"], DurabilityPolicy.VOLATILE),
    )  # fmt: skip


def message_class(type_name: str) -> type:
    pkg, ns, name = _type_name(type_name).split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError):
        raise ReplayError(
            f"{type_name}: no Python message class installed; install {pkg} or leave the "
            "topic out with --topics"
        ) from None


class ReplayNode(Node):
    """One publisher per replayed topic (the QoS :mod:`.replay` chose) and one for /clock."""

    def __init__(
        self, topics: dict[str, str], qos: dict[str, dict[str, Any]], *, clock: bool = True,
        **kwargs: Any,
    ) -> None:  # fmt: skip
        super().__init__("replay", **kwargs)
        self.pubs = {
            t: self.create_publisher(message_class(typ), t, qos_profile(qos[t]))
            for t, typ in topics.items()
        }
        self.clock_pub = (
            self.create_publisher(Clock, CLOCK, QoSProfile(depth=10)) if clock else None
        )
        self.counts = dict.fromkeys(topics, 0)

    def flush(self, timeout_s: float = 2.0) -> bool:
        """Wait until subscribers acknowledged every reliable message (or ``timeout_s``).

        Without it the last messages can be lost: a writer that is destroyed right after
        publishing does not deliver what is still in flight.
        """
        from rclpy.duration import Duration

        deadline = Duration(seconds=timeout_s)
        pubs = [*self.pubs.values(), *([self.clock_pub] if self.clock_pub else [])]
        return all(p.wait_for_all_acked(deadline) for p in pubs)

    def publish_item(self, item: Item) -> None:
        self.pubs[item.topic].publish(item.data)
        self.counts[item.topic] += 1

    def publish_clock(self, t_ns: int) -> None:
        if self.clock_pub is None:
            return
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
        self.clock_pub.publish(msg)
