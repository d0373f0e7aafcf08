"""The ``recorder`` node: writes the run to MCAP in rosbag2's conventions (``records.bag``).

Subscriptions take the serialized bytes (``raw=True``), so nothing is deserialized or
re-serialized on the way to disk. Each message is stamped with its receive time on the node
clock, as rosbag2 does: with ``use_sim_time`` and a ``/clock`` publisher (the ``sim`` node) the
log times are simulation time, so a faster-than-real-time run reads back on the simulator's
time axis; before the first ``/clock`` message ROS time is 0. Flushing runs on the steady
clock regardless, so a SIGKILL loses at most about ``1.5 * flush_period_s`` of data.

Contract topics are subscribed at once with a QoS that matches their publishers (best effort
for ``range``, so sensor-data publishers connect; transient local for the latched setpoint).
Other listed topics, and with ``discover`` every new topic, are subscribed once a publisher
shows up, with rosbag2's rule: reliable / transient local only if every publisher offers it.
A topic's MCAP channel is created with its first message, when its publishers' offered QoS
and type hash are known.

Parameters are read-only: restart the recorder to change them (a new file is the point).
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

import rclpy.logging
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.records import bag, contract
from blimp_snn_ros.common import ERROR as DIAG_ERROR
from blimp_snn_ros.common import (
    OK,
    WARN,
    Diagnostics,
    QosWatch,
    check_param_args,
    declare,
    message_class,
    qos,
    run,
    started_with,
)

DEFAULT_PATH = "runs/run-%Y%m%d-%H%M%S.mcap"
RECORD_DEPTH = 100
"""Deep queues: a slow disk write or a stalled executor must not drop messages."""

CONTRACT: dict[str, tuple[type, QoSProfile]] = {
    t.name: (message_class(t.type), qos(t.qos, depth=RECORD_DEPTH))
    for t in contract.TOPICS if t.recorded
}
"""The recorded rows of the contract: message class, and the contract's QoS (best effort
for ``range``, so sensor-data publishers connect; transient local for the latched setpoint)
with deep queues."""
DISCOVERY_PERIOD_S = 1.0


def adapt_to_offers(offers: list[QoSProfile]) -> QoSProfile:
    """rosbag2's request QoS: reliable / transient local only when every publisher offers it."""
    reliable = bool(offers) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = bool(offers) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers
    )
    return qos(
        {"reliability": "reliable" if reliable else "best_effort",
         "durability": "transient_local" if latched else "volatile"},
        depth=RECORD_DEPTH,
    )  # fmt: skip


ANALYSED = (contract.SETPOINT, contract.RANGE)
"""Topics a recording needs for ``blimp-snn analyze`` (with ``sim/altitude`` or ``range``:
``range`` is what a real flight has); leaving one out of ``topics`` is a warning."""


class Recorder(Node):
    """Subscribes to the run's topics and appends every message to one MCAP file."""

    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("recorder", **node_kwargs)
        try:
            path = declare(
                self, "path", DEFAULT_PATH,
                "Output MCAP file; strftime fields are filled in at start, parent folders "
                "are created.", read_only=True,
            )
            topics = declare(
                self, "topics", list(CONTRACT),
                "Topics to record (relative names resolve in the node's namespace).",
                read_only=True,
            )
            self.discover: bool = declare(
                self, "discover", False,
                "Also record every topic that appears (checked once a second).", read_only=True,
            )
            flush_period_s = declare(
                self, "flush_period_s", bag.DEFAULT_FLUSH_PERIOD_S,
                "Longest time data waits in memory; a hard kill loses at most ~1.5x this.",
                low=0.05, high=10.0, read_only=True,
            )
            chunk_size = declare(
                self, "chunk_size", bag.DEFAULT_CHUNK_SIZE,
                "MCAP chunk size limit in bytes (chunks also close every flush period).",
                low=4096, high=64 * 2**20, read_only=True,
            )
            compression = declare(
                self, "compression", "none", "Chunk compression.",
                choices=tuple(bag.COMPRESSIONS), read_only=True,
            )
            fsync = declare(
                self, "fsync", False,
                "fsync at every flush, so a power cut also loses at most one flush period.",
                read_only=True,
            )
            overwrite = declare(
                self, "overwrite", False, "Replace an existing file at path.", read_only=True,
            )
        except ParameterException as exc:
            raise ConfigError("recorder parameters", None, str(exc)) from exc
        if compression not in bag.COMPRESSIONS:
            raise ConfigError(
                "recorder parameters", "compression",
                f"{compression!r}; use one of {', '.join(bag.COMPRESSIONS)}",
            )
        argv = started_with(self.context)
        if argv is not None:  # (common.run checks again; here it comes before the file opens:
            check_param_args(self, argv)  # a refused start must not truncate a recording)
        topics = self._resolve(topics)
        needed = [self.resolve_topic_name(t) for t in ANALYSED]
        left_out = [t for t in needed if t not in topics]
        if left_out and not self.discover:  # (a given list replaces the contract's)
            self.get_logger().warning(
                f"topics leaves out {', '.join(left_out)}: blimp-snn analyze needs "
                f"{' and '.join(needed)} (give them too, or -p discover:=true)")  # fmt: skip
        self.path = Path(time.strftime(path)).expanduser()
        self.bag = bag.BagWriter(
            self.path, chunk_size=chunk_size, flush_period_s=flush_period_s,
            compression=compression, fsync=fsync, overwrite=overwrite,
        )
        self._subs: dict[str, object] = {}
        self.qos_watch = QosWatch(self)
        self._pending: set[str] = set()
        self.skipped: dict[str, str] = {}
        self.failure: str | None = None
        self._early: list[tuple[str, str, bytes]] = []
        """Messages taken on simulated time before the first /clock (:meth:`_on_message`)."""
        try:
            for topic in topics:
                self._want(topic)
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._flush_timer = self.create_timer(
                flush_period_s / 2, self._flush, clock=steady
            )
            self._discovery_timer = self.create_timer(
                DISCOVERY_PERIOD_S, self._discover_topics, clock=steady,
                autostart=bool(self._pending) or self.discover,
            )
            self._diagnostics = Diagnostics(self, self._status, hardware_id=str(self.path))
        except BaseException:
            self.bag.discard()
            raise
        self.get_logger().info(f"recording to {self.path}")

    # -- subscriptions -----------------------------------------------------------------------

    def _resolve(self, names: list[str]) -> list[str]:
        """Fully qualified, de-duplicated topic names; a malformed one is a ConfigError."""
        out: list[str] = []
        for name in names:
            try:
                topic = self.resolve_topic_name(name)
            except _rclpy.RCLError as exc:
                raise ConfigError("recorder parameters", "topics", f"{name!r}: {exc}") from None
            if topic not in out:
                out.append(topic)
        return out

    def _want(self, topic: str) -> None:
        contract = {self.resolve_topic_name(t): v for t, v in CONTRACT.items()}
        if topic in contract:
            cls, qos = contract[topic]
            self._subscribe(topic, cls, qos)
        else:
            self._pending.add(topic)

    def _subscribe(self, topic: str, cls: type, qos: QoSProfile) -> None:
        callback = functools.partial(self._on_message, topic, bag.type_name(cls))
        self._subs[topic] = self.create_subscription(
            cls, topic, callback, qos, raw=True,
            event_callbacks=self.qos_watch.callbacks(topic, qos))  # fmt: skip

    def _discover_topics(self) -> None:
        """Subscribe to waited-for (or, with ``discover``, any) topics that have appeared."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self.skipped:
                continue
            if topic not in self._pending and not (
                self.discover and not topic_or_service_is_hidden(topic)
            ):
                continue
            try:
                cls = message_class(types[0])
            except bag.BagError as exc:
                self._skip(topic, str(exc))
                continue
            offers = [
                i.qos_profile for i in self.get_publishers_info_by_topic(topic)
                if i.topic_type == types[0]
            ]
            if not offers:
                continue  # only subscribers so far: wait for a publisher to adapt to
            self._pending.discard(topic)
            self._subscribe(topic, cls, adapt_to_offers(offers))
            self.get_logger().info(f"recording {topic} ({types[0]})")
        if not self._pending and not self.discover:
            self._discovery_timer.cancel()

    def _skip(self, topic: str, reason: str) -> None:
        self.skipped[topic] = reason
        self._pending.discard(topic)
        sub = self._subs.pop(topic, None)
        if sub is not None:
            self.destroy_subscription(sub)
        self.get_logger().warning(f"not recording {topic}: {reason}")

    # -- writing -----------------------------------------------------------------------------

    def _on_message(self, topic: str, type_name: str, data: bytes) -> None:
        if self.failure is not None or self.bag.closed:
            return
        self.qos_watch.seen(topic)
        clock = self.get_clock()
        now = clock.now().nanoseconds
        if now == 0 and getattr(clock, "ros_time_is_active", False):
            # On simulated time before the first /clock: stamped 0, a latched setpoint was
            # the flight's start and every other topic came a minute later (a recorder
            # started after the sim). Held, and written at the first clock time instead.
            self._early.append((topic, type_name, data))
            return
        if self._early:
            early, self._early = self._early, []
            for item in early:
                self._write(*item, now)
        self._write(topic, type_name, data, now)

    def _write(self, topic: str, type_name: str, data: bytes, now: int) -> None:
        if self.failure is not None or self.bag.closed:
            return
        try:
            if not self.bag.has_topic(topic):
                infos = [
                    i for i in self.get_publishers_info_by_topic(topic)
                    if i.topic_type == type_name
                ]
                hashes = [str(i.topic_type_hash) for i in infos]
                self.bag.add_topic(
                    topic, type_name, offered_qos=[i.qos_profile for i in infos],
                    hash_string=next((h for h in hashes if h.startswith("RIHS")), None),
                )
            self.bag.write(topic, data, now)
        except bag.BagError as exc:
            self._skip(topic, str(exc))
        except OSError as exc:
            self._fail(exc)

    def _flush(self) -> None:
        if self.failure is not None or self.bag.closed:
            return
        try:
            self.bag.maybe_flush()
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        """Stop recording after a write error (disk full, card removed): say so, loudly."""
        self.failure = f"writing {self.path} failed: {exc.strerror or exc}"
        self.get_logger().error(self.failure + "; recording stopped")
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()

    def _status(self) -> tuple[int, str, dict[str, object]]:
        counts = self.bag.message_counts
        age = time.monotonic() - self.bag.last_flush
        values: dict[str, object] = {
            "path": self.path,
            "messages": sum(counts.values()),
            "bytes": self.bag.bytes_written,
            "last_flush_age_s": f"{age:.2f}",
            **{f"messages {t}": n for t, n in sorted(counts.items())},
        }
        if self._pending:
            values["waiting for publishers"] = " ".join(sorted(self._pending))
        for topic, reason in sorted(self.skipped.items()):
            values[f"skipped {topic}"] = reason
        if self.failure is not None:
            return DIAG_ERROR, self.failure, values
        if self.bag.closed:
            return WARN, "closed", values
        if age > 3 * self.bag.flush_period_s + 1.0:
            return WARN, f"no flush for {age:.1f} s (executor stalled?)", values
        if self.qos_watch.mismatch:
            return WARN, "; ".join(self.qos_watch.warnings()), values
        return OK, f"recording {len(counts)} topics", values

    def close(self) -> None:
        """Finalise the file (summary, indexes, footer); called by ``common.run`` on exit.

        Logs through a logger without a rosout publisher: after SIGINT the context is gone.
        """
        if self.bag.closed:
            return
        log = rclpy.logging.get_logger(f"{self.get_logger().name}.close")
        early, self._early = self._early, []
        for item in early:  # (no /clock ever came: kept, at 0)
            self._write(*item, 0)
        try:
            self.bag.close()
        except OSError as exc:
            log.error(f"finishing {self.path} failed: {exc.strerror or exc}")
            return
        total = sum(self.bag.message_counts.values())
        log.info(f"wrote {total} messages to {self.path}")


def main(args: list[str] | None = None) -> int:
    """Console entry point: ``recorder --ros-args -p path:=runs/x.mcap``."""
    # The EventsExecutor, as every node: it once hung here after finalising the file (1 of
    # 8 stops, 2026-12-16), before common.run shut the executor down ahead of the node; with
    # that order 0 of 30 recorder stops hung (tests/shutdown_stress.py --stops 180), and on
    # the 2-core machine lockstep runs 1.2x faster than with this node's old
    # SingleThreadedExecutor, whose Python wait set took the loop's CPU (docs/ros.md).
    return run(Recorder, args)
