"""The ``replay`` node: publishers for a recording's topics and ``/clock``.

It only wires ROS: the reading, QoS choice and timing live in
:mod:`blimp_snn_core.records.replay` and are tested without ROS; ``blimp-snn replay``
(:mod:`blimp_snn_ros.graph.replay`) conducts it. Payloads are published as the recorded
CDR bytes (``publish`` takes ``bytes``), so nothing is deserialized on the way.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

from blimp_snn_core.records.replay import CLOCK, Item
from blimp_snn_ros.common import message_class, qos


class ReplayNode(Node):
    """One publisher per replayed topic (the QoS the planner chose) and one for /clock."""

    def __init__(
        self, topics: dict[str, str], qos_by_topic: dict[str, dict[str, Any]], *,
        clock: bool = True, **kwargs: Any,
    ) -> None:  # fmt: skip
        super().__init__("replay", **kwargs)
        self.pubs = {
            t: self.create_publisher(message_class(typ), t, qos(qos_by_topic[t]))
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
