"""Test plumbing for in-process node tests: isolated context, a probe node, simulated time.

Not a test module. Each test builds its own :class:`Harness` (nothing shared between tests);
the process has its own ROS_DOMAIN_ID and each harness its own namespace.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

DOMAIN_ID = 60 + os.getpid() % 40
_ns = itertools.count()


def sim_time_overrides(**params) -> list[Parameter]:
    return [Parameter("use_sim_time", value=True)] + [
        Parameter(k, value=v) for k, v in params.items()
    ]


class Harness:
    """A context, a probe node publishing /clock, and an executor spinning both."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.namespace = f"/t{os.getpid()}_{next(_ns)}"
        self.probe = rclpy.create_node("probe", namespace=self.namespace, context=self.context)
        self.clock_pub = self.probe.create_publisher(Clock, "/clock", 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.probe)
        self.nodes: list = []
        self.t = 0.0

    def add(self, make: Callable, **params):
        """Build a node under test (sim time on) in this harness's namespace."""
        node = make(
            context=self.context,
            namespace=self.namespace,
            parameter_overrides=sim_time_overrides(**params),
        )
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin(self, seconds: float = 0.2, until: Callable[[], bool] | None = None) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return True
        return until is None

    def set_time(self, t: float, settle: float = 0.05) -> None:
        """Publish /clock = t and let the callbacks that it makes due run."""
        self.t = t
        sec, nsec = divmod(round(t * 1e9), 1_000_000_000)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = sec, nsec
        self.clock_pub.publish(msg)
        self.spin(settle)

    def advance(self, seconds: float, step: float = 0.02, settle: float = 0.01) -> None:
        n = round(seconds / step)
        t0 = self.t
        for k in range(1, n + 1):
            self.set_time(t0 + k * step, settle)

    def close(self) -> None:
        for node in self.nodes:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        self.probe.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)
