"""The conductor's watch on /clock while flying (``Conductor.fly``)."""

from __future__ import annotations

import itertools
import os
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rosgraph_msgs.msg import Clock  # noqa: E402

from blimp_snn_ros.graph.conductor import FLY_POLL_S, Conductor  # noqa: E402

DOMAIN_ID = 100 + (os.getpid() + 37) % 100


def test_fly_takes_the_latest_clock_at_every_look():
    """The conductor sleeps between looks at /clock (it only watches the loop): each look
    must take the clock that came meanwhile. A clock 200 times a second, so one is always
    waiting: the simulated times seen at successive looks nearly all differ (a spin that
    took nothing on every other look saw each time twice)."""
    pub_ctx = rclpy.Context()
    rclpy.init(context=pub_ctx, domain_id=DOMAIN_ID)
    node = rclpy.create_node("clock_source", context=pub_ctx)
    pub = node.create_publisher(Clock, "/clock", 10)
    stop = threading.Event()

    def publish() -> None:
        t_ns = 0
        while not stop.is_set():
            t_ns += 10_000_000  # 10 ms of simulated time each 5 ms: 2x real time
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
            pub.publish(msg)
            time.sleep(0.005)

    seen: list[float] = []
    try:
        with Conductor("fly_test", domain_id=DOMAIN_ID) as graph:
            deadline = time.monotonic() + 10.0
            while graph.node.count_publishers("/clock") < 1 and time.monotonic() < deadline:
                graph.spin(0.05)
            source = threading.Thread(target=publish, daemon=True)
            source.start()
            t0 = time.monotonic()
            graph.fly(3.0, timeout_s=30.0, progress=seen.append)
            wall = time.monotonic() - t0
    finally:
        stop.set()
        node.destroy_node()
        rclpy.try_shutdown(context=pub_ctx)
    assert graph.sim_time_s >= 3.0
    looks = len(seen)
    assert looks >= 0.5 * wall / FLY_POLL_S, (looks, wall)  # it did sleep and look
    repeats = sum(a == b for a, b in itertools.pairwise(seen))
    assert repeats <= 0.2 * looks, (repeats, looks, seen[:12])
