"""The in-process harness waits on conditions, not wall-time windows (a loaded machine).

A node whose callbacks stall (here: sleep 0.2 s, longer than the 30-50 ms settle windows
the harness used to spin) must still have its messages seen when ``set_time`` returns.
"""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402
from ros_harness import Harness  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from blimp_snn_ros.common import COMMAND_QOS, SENSOR_QOS  # noqa: E402

STALL_S = 0.2


class Slow(Node):
    """Ticks every 0.1 s of sim time, stalls, then publishes; echoes what it hears, slowly."""

    def __init__(self, **kwargs) -> None:
        super().__init__("slow", **kwargs)
        self.out = self.create_publisher(Float64, "out", COMMAND_QOS)
        self.heard: list[float] = []
        self.create_subscription(Float64, "in", self.on_in, SENSOR_QOS)
        self.create_timer(0.1, self.tick)

    def tick(self) -> None:
        time.sleep(STALL_S)
        self.out.publish(Float64(data=self.get_clock().now().nanoseconds * 1e-9))

    def on_in(self, msg: Float64) -> None:
        time.sleep(STALL_S)
        self.heard.append(msg.data)


@pytest.fixture
def h():
    h = Harness()
    yield h
    h.close()


def test_set_time_returns_with_the_stalled_ticks_output_in(h):
    node = h.add(Slow)
    got: list[float] = []
    h.probe.create_subscription(Float64, "out", lambda m: got.append(m.data), COMMAND_QOS)
    h.start()
    for k in range(1, 4):
        h.set_time(0.1 * k + 0.001)
        assert node.get_clock().now().nanoseconds == round((0.1 * k + 0.001) * 1e9)
        assert len(got) == k and got[-1] == pytest.approx(0.1 * k + 0.001)  # no extra spin


def test_wait_delivered_waits_for_a_slow_best_effort_subscriber(h):
    node = h.add(Slow)
    pub = h.probe.create_publisher(Float64, "in", SENSOR_QOS)
    h.start()
    for k in range(3):
        n = h.delivered(node, "in")
        pub.publish(Float64(data=float(k)))
        h.wait_delivered(node, "in", n + 1)
        assert node.heard[-1] == float(k)


def test_a_condition_that_never_holds_fails_naming_it(h):
    with pytest.raises(AssertionError, match="waiting for nothing"):
        h.spin_until(lambda: False, "nothing", timeout=0.2)
