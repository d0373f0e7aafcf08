"""Synthetic recorded flights for the analysis, replay and dataset tests (written fresh each call).

:func:`step_response` is a flight whose figures are known by construction; :func:`write_flight`
writes any flight with :class:`blimp_snn_core.records.bag.BagWriter` as our recorder does (topics
``/range`` ...) or as ``ros2 bag record`` does with wall-clock log times and ``/clock``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from blimp_snn_core.pid import REFERENCE_GAINS, pid_terms

ROSBAG2_QOS = (
    "- history: keep_last\n  depth: 7\n  reliability: best_effort\n  durability: volatile\n"
    "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n"
    "  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
    "  avoid_ros_namespace_conventions: false"
)
WALL_EPOCH_NS = 1_765_000_000_000_000_000


@dataclass
class FlightSpec:
    """Signals of a flight: setpoint changes, 100 Hz altitude, 10 Hz controller output."""

    setpoints: list[tuple[float, float]]
    """(time s, level m) of each setpoint message."""
    t_alt: np.ndarray
    altitude: np.ndarray
    t_ctl: np.ndarray
    error: np.ndarray | None
    command: np.ndarray | None
    terms: dict[str, np.ndarray] = field(default_factory=dict)
    mode: str | None = None
    """Written as the controller's /diagnostics ``mode`` value when set."""
    period_s: float | str | tuple[float, ...] | None = None
    """Written beside ``mode`` as the controller's ``period_s`` when both are set; a tuple
    takes turns, one a second (two controllers, or a restart with another period)."""


def step_response(
    *, overshoot: float = 0.2, offset: float = 0.03, duration: float = 50.0
) -> FlightSpec:
    """0.5 m until t = 10 s, then 1.0 m. The altitude ramps at 0.5 m/s to 1 + overshoot,
    decays linearly over 2 s to 1 - offset and stays there; the command is 1 V throughout.

    Known figures: rise 0.8 s (0.55 m at +0.1 s, 0.95 m at +0.9 s), overshoot ``overshoot``,
    steady-state |e| ``offset``, oscillation 0, effort 1 V; with the defaults the altitude
    enters the 5 cm band for good at +2.70 s.
    """
    t = np.round(np.arange(0.0, duration, 0.01), 6)
    peak = 1.0 + overshoot
    t_peak = (peak - 0.5) / 0.5
    s = t - 10.0
    y = np.where(s < 0, 0.5, 0.5 + 0.5 * s)
    decay = peak + (1.0 - offset - peak) * (s - t_peak) / 2.0
    y = np.where(s >= t_peak, np.maximum(decay, 1.0 - offset), y)
    t_ctl = np.round(np.arange(0.05, duration, 0.1), 6)
    ref = np.where(t_ctl < 10.0, 0.5, 1.0)
    y_ctl = np.interp(t_ctl, t, y)
    return FlightSpec([(0.0, 0.5), (10.0, 1.0)], t, y, t_ctl, ref - y_ctl,
                      np.ones(t_ctl.size))  # fmt: skip


def pid_flight(seed: int, duration: float = 150.0, *, mode: str | None = "pid") -> FlightSpec:
    """A flight whose command is the reference PID of its (noisy, wandering) error."""
    rng = np.random.default_rng(seed)
    t_ctl = np.round(np.arange(0.0, duration, 0.1), 6) + 0.05
    levels = [(0.0, 0.8), (duration / 3, 1.3), (2 * duration / 3, 0.6)]
    ref = np.select([t_ctl >= a for a, _ in reversed(levels)], [v for _, v in reversed(levels)])
    y = ref - 0.3 * np.exp(-((t_ctl % (duration / 3)) / 8.0)) * np.cos(t_ctl) \
        + rng.normal(0, 0.01, t_ctl.size)
    err = ref - y
    terms = pid_terms(err, REFERENCE_GAINS)
    return FlightSpec(levels, t_ctl, y, t_ctl, err, terms["u"],
                      {k: terms[k] for k in ("p", "i", "d")}, mode)  # fmt: skip


def write_flight(
    path: Path,
    spec: FlightSpec,
    *,
    slash: bool = True,
    rosbag2: bool = False,
    true_altitude: bool = True,
    lidar: bool = True,
    chunk_size: int = 256 * 1024,
    flush_every: int | None = None,
    then: FlightSpec | None = None,
) -> Path:
    """Write ``spec`` as an MCAP; ``rosbag2``: wall-clock log times, ``/clock``, QoS metadata.

    ``then``: a second flight written after the first, its clock starting again at 0 (a
    simulation restarted while the recorder ran).

    ``flush_every`` closes a chunk every that many messages (so a cut file keeps most chunks).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float64

    from blimp_snn_core.records.bag import BagWriter

    pre = "/" if slash else ""

    def stamp(msg, t: float) -> None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round(t * 1e9), 1_000_000_000)

    def events_of(spec: FlightSpec) -> list[tuple[float, int, str, object]]:
        events: list[tuple[float, int, str, object]] = []
        for t, level in spec.setpoints:
            events.append((t, 0, "altitude_setpoint", Float64(data=float(level))))
        for t, z in zip(spec.t_alt.tolist(), spec.altitude.tolist(), strict=True):
            if true_altitude:
                m = PointStamped()
                stamp(m, t)
                m.point.z = z
                events.append((t, 1, "sim/altitude", m))
            if lidar:
                r = Range(min_range=0.1, max_range=12.0, range=z)
                stamp(r, t)
                events.append((t, 2, "range", r))
        for k, t in enumerate(spec.t_ctl.tolist()):
            if spec.command is not None:
                events.append((t, 3, "motor_command", Float64(data=float(spec.command[k]))))
            if spec.error is not None:
                events.append((t, 4, "controller/error", Float64(data=float(spec.error[k]))))
            for name, v in spec.terms.items():
                events.append((t, 5, f"controller/{name}", Float64(data=float(v[k]))))
        if spec.mode is not None:
            for t in np.arange(0.0, float(spec.t_ctl[-1]), 1.0).tolist():
                kv = [KeyValue(key="mode", value=spec.mode)]
                if spec.period_s is not None:
                    periods = (spec.period_s if isinstance(spec.period_s, tuple)
                               else (spec.period_s,))  # fmt: skip
                    period = periods[round(t) % len(periods)]  # (a tuple: controllers in turn)
                    kv.append(KeyValue(key="period_s", value=str(period)))
                st = DiagnosticStatus(name="controller", message="flying", values=kv)
                events.append((t, 6, "diagnostics", DiagnosticArray(status=[st])))
        if rosbag2:
            for t in np.arange(0.0, float(spec.t_ctl[-1]), 0.01).tolist():
                c = Clock()
                c.clock.sec, c.clock.nanosec = divmod(round(t * 1e9), 1_000_000_000)
                events.append((t, -1, "clock", c))
        return sorted(events, key=lambda e: (e[0], e[1]))

    events = events_of(spec) + (events_of(then) if then is not None else [])
    with BagWriter(path, chunk_size=chunk_size, serialize=serialize_message) as bag:
        for k, (t, _, topic, msg) in enumerate(events):
            name = "/" + topic if topic in ("clock", "diagnostics") else pre + topic
            ns = round(t * 1e9) + (WALL_EPOCH_NS + round(t * 1e9 * 0.1) if rosbag2 else 0)
            qos = {"offered_qos": ROSBAG2_QOS if topic == "range" else "[]"} if rosbag2 else {}
            bag.write_message(name, msg, ns, **qos)
            if flush_every and k % flush_every == flush_every - 1:
                bag.flush()
    return path


@dataclass
class Rec:
    """One message of a file being rewritten (:func:`rewrite`): ``channel`` is the key that
    gives it its channel (two keys on one topic: two channels), ``schema`` (name, encoding,
    text)."""

    topic: str
    schema: tuple[str, str, bytes]
    log_ns: int
    data: bytes
    channel: str


def rewrite(src: Path, dst: Path, change, *, compression: str = "zstd", index: bool = True,
            chunk_size: int = 1024 * 1024) -> Path:  # fmt: skip
    """Copy ``src`` as another writer would: ``change(list[Rec]) -> list[Rec]`` edits the
    messages (in file order) before they are written, with mcap's own writer (chunks
    ``compression``; ``index`` False: no message indexes and no summary)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, IndexType, Writer

    with open(src, "rb") as f:
        recs = [Rec(c.topic, (s.name, s.encoding, s.data), m.log_time, m.data, c.topic)
                for s, c, m in make_reader(f).iter_messages(log_time_order=False)]  # fmt: skip
    recs = change(recs)
    kw = {} if index else dict(index_types=IndexType.NONE, repeat_channels=False,
                               repeat_schemas=False, use_statistics=False,
                               use_summary_offsets=False)  # fmt: skip
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType[compression.upper()], chunk_size=chunk_size,
                   **kw)  # fmt: skip
        w.start(profile="ros2", library="libmcap 1.4.0")
        schemas: dict[tuple[str, str, bytes], int] = {}
        chans: dict[str, int] = {}
        for r in recs:
            if r.schema not in schemas:
                schemas[r.schema] = w.register_schema(*r.schema)
            if r.channel not in chans:
                chans[r.channel] = w.register_channel(r.topic, "cdr", schemas[r.schema])
            w.add_message(chans[r.channel], r.log_ns, r.data, r.log_ns)
        w.finish()
    return dst
