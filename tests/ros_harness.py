"""Test plumbing for in-process node tests: isolated context, a probe node, simulated time.

Not a test module. Each test builds its own :class:`Harness` (nothing shared between tests);
the process has its own ROS_DOMAIN_ID and each harness its own namespace.

No fixed wall-time windows: a loaded machine stretches every delay, so each wait is on a
condition (discovery matched, the nodes' clocks at the published time, reliable messages
acknowledged, a subscription's delivery count) with a generous timeout that only a real
failure reaches.
"""

from __future__ import annotations

import collections
import itertools
import os
import time
from collections.abc import Callable

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor, TimeoutException
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

DOMAIN_ID = 60 + os.getpid() % 40
TIMEOUT_S = 20.0
"""How long any condition may take before the test fails (never reached when all is well)."""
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
        self.deliveries: collections.Counter[tuple[int, str]] = collections.Counter()
        """(id(node), topic) -> messages the node's subscription callbacks have run for."""

    def add(self, make: Callable, **params):
        """Build a node under test (sim time on) in this harness's namespace."""
        node = make(
            context=self.context,
            namespace=self.namespace,
            parameter_overrides=sim_time_overrides(**params),
        )
        self.nodes.append(node)
        self.executor.add_node(node)
        for sub in node.subscriptions:
            sub.callback = self._counting(node, sub.topic_name, sub.callback)
        return node

    def _counting(self, node, topic: str, callback: Callable) -> Callable:
        def counted(*args):
            out = callback(*args)
            self.deliveries[(id(node), topic)] += 1
            return out

        return counted

    def delivered(self, node, topic: str) -> int:
        """How many ``topic`` messages (relative to the namespace) ``node`` has handled."""
        name = topic if topic.startswith("/") else f"{self.namespace}/{topic}"
        return self.deliveries[(id(node), name)]

    # -- waiting -------------------------------------------------------------------------------

    def spin(self, seconds: float = 0.2, until: Callable[[], bool] | None = None) -> bool:
        """Spin up to ``seconds``, or until ``until()`` holds; return whether it held."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return True
        return until is None

    def spin_until(self, until: Callable[[], bool], what: str, timeout: float = TIMEOUT_S) -> None:
        """Spin until ``until()`` holds; fail the test naming ``what`` after ``timeout``."""
        if until():
            return
        assert self.spin(timeout, until), f"timed out after {timeout} s waiting for {what}"

    def wait_delivered(self, node, topic: str, count: int) -> None:
        """Spin until ``node`` has handled at least ``count`` messages on ``topic``."""
        self.spin_until(lambda: self.delivered(node, topic) >= count,
                        f"{node.get_name()} to receive {count} on {topic}")  # fmt: skip

    def _all(self) -> list:
        return [self.probe, *self.nodes]

    def wait_matched(self) -> None:
        """Spin until every publisher/subscription pair on one topic in the harness matched."""
        pubs = [p for n in self._all() for p in n.publishers]
        subs = [s for n in self._all() for s in n.subscriptions]

        def matched() -> bool:
            for p in pubs:
                want = sum(s.topic_name == p.topic_name for s in subs)
                if p.get_subscription_count() < want:
                    return False
            for s in subs:
                want = sum(p.topic_name == s.topic_name for p in pubs)
                if s.get_publisher_count() < want:
                    return False
            return True

        self.spin_until(matched, "discovery between the probe and the nodes")

    def settle(self) -> None:
        """Run every callback that is ready, until reliable messages sent are all handled.

        After a round of ready callbacks, each reliable publisher waits for its readers'
        acknowledgements (the message is then in their queues), and the next round takes
        them; done when a round finds nothing to run. Best-effort messages are not covered:
        wait for those with :meth:`wait_delivered`.
        """
        while self._drain():
            for node in self._all():
                for pub in node.publishers:
                    pub.wait_for_all_acked(Duration(seconds=TIMEOUT_S))

    def _drain(self) -> bool:
        ran = False
        while True:
            try:
                handler, _, _ = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except TimeoutException:
                return ran
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            ran = True

    # -- simulated time ------------------------------------------------------------------------

    def set_time(self, t: float, settle: float = 0.0) -> None:
        """Publish /clock = t, wait until every node's clock reads it, run what became due.

        ``settle`` (s of extra spinning) is for callers that stamp probe receipts with
        :attr:`t` and want best-effort messages in too; conditions are preferred.
        """
        self.t = t
        t_ns = round(t * 1e9)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock_pub.publish(msg)
        self.spin_until(
            lambda: all(n.get_clock().now().nanoseconds >= t_ns for n in self.nodes),
            f"the nodes' clocks to read t = {t} s",
        )
        self.settle()
        if settle > 0:
            self.spin(settle)

    def start(self, t: float = 0.001) -> None:
        """Discovery matched, then the first /clock: the nodes are ready for a test."""
        self.wait_matched()
        self.set_time(t)

    def advance(self, seconds: float, step: float = 0.02, settle: float = 0.0) -> None:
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
