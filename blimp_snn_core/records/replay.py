"""``blimp-snn replay``: republish a recorded run over ROS 2 with its timing and ``/clock``.

What it publishes, and why:

* every recorded topic (or those in ``--topics``), the recorded CDR bytes unchanged (never
  decoded and re-encoded: what a subscriber gets is what was flown), in log-time order, each
  at ``wall start + (log time - first log time) / rate``;
* ``/clock`` (rosgraph_msgs/Clock) with the recording's log time, like ``ros2 bag play
  --clock``: our recorder logs sim time, so nodes with ``use_sim_time`` (a live controller,
  a visualiser) run on the flight's own clock. It is published before each message whose
  time is later than the last one published, and every ``--clock-period`` of recording time
  between messages, so timers tick through quiet stretches. A recorded ``/clock`` topic is
  then not republished (two clocks would fight); ``--no-clock`` republishes it instead.
* ``--loop`` starts over at the end with the clock still increasing (each pass shifted by
  the recording's span plus one clock period): a controller's timer never sees time jump
  back. Message header stamps stay as recorded.

QoS per topic: the contract's (:mod:`blimp_snn_core.records.contract`: ``range`` sensor data,
the setpoint latched, the rest reliable 10) for contract topics, so our own subscribers match;
for any other topic the recorded publishers' ``offered_qos_profiles`` with rosbag2's rule
(reliable / transient local only if every recorded publisher offered it, the deepest
history); without that metadata reliable, keep last 10.

To drive a live controller from a flight, replay only its inputs (``--topics range
altitude_setpoint``), or its ``motor_command`` would meet the live one. SIGINT / SIGTERM
stop the replay between messages and exit 0.

Here the ROS-free half, tested without ROS: reading (:func:`load_recording`), QoS
(:func:`topic_qos`), timing (:func:`events`, :func:`play`). The ROS half (the ``replay``
node and the command that conducts it) wraps these.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blimp_snn_core.errors import RecordError
from blimp_snn_core.records import contract
from blimp_snn_core.records.bag import ReadReport, read_records
from blimp_snn_core.records.flights import FirstFlight, check_header, drop_copies

CLOCK = contract.CLOCK
DEFAULT_QOS = contract.RELIABLE.as_dict()
SLICE_S = 0.05
"""Longest sleep between stop checks: SIGINT is honoured within this."""


class ReplayError(RecordError):
    """A recording cannot be replayed as asked; the message names the file or topic."""


@dataclass(frozen=True)
class Item:
    """One recorded message: log time (ns), topic, type (pkg/msg/Type), CDR bytes."""

    log_ns: int
    topic: str
    type_name: str
    data: bytes


@dataclass
class Recording:
    """The messages to replay, each topic's type and QoS, and what was lost, if anything."""

    path: Path
    items: list[Item]
    types: dict[str, str]
    qos: dict[str, dict[str, Any]]
    damage: str | None = None
    notes: list[str] = field(default_factory=list)
    """What else the reader left out (a second flight in the file: :class:`FirstFlight`)."""


# ---------------------------------------------------------------------------------------------
# Reading (no rclpy)
# ---------------------------------------------------------------------------------------------


def _policy(value: Any, names: dict[int, str]) -> str:
    """rosbag2 writes policies by name (Jazzy) or by rmw enum number (older releases)."""
    if isinstance(value, int):
        return names.get(value, "system_default")
    return str(value).strip().lower()


def offered_qos(text: str) -> dict[str, Any] | None:
    """Publisher QoS from rosbag2's ``offered_qos_profiles`` YAML, with rosbag2's adaptation."""
    import yaml

    try:
        offers = yaml.safe_load(text or "[]")
    except yaml.YAMLError:
        return None
    if not isinstance(offers, list) or not offers or not all(isinstance(o, dict) for o in offers):
        return None
    rel = [_policy(o.get("reliability"), {1: "reliable", 2: "best_effort"}) for o in offers]
    dur = [_policy(o.get("durability"), {1: "transient_local", 2: "volatile"}) for o in offers]
    depths = [int(o.get("depth") or 0) for o in offers]
    return {
        "reliability": "reliable" if all(r == "reliable" for r in rel) else "best_effort",
        "durability": "transient_local" if all(d == "transient_local" for d in dur)
        else "volatile",
        "depth": max(1, max(depths)) if any(depths) else DEFAULT_QOS["depth"],
    }  # fmt: skip


def topic_qos(topic: str, metadata: dict[str, str]) -> dict[str, Any]:
    """The QoS to publish ``topic`` with: the contract's, else the recorded offers, else 10."""
    row = contract.lookup(topic)
    if row is not None:
        return row.qos.as_dict()
    return offered_qos(metadata.get("offered_qos_profiles", "")) or dict(DEFAULT_QOS)


def _normalise(topics: Iterable[str]) -> set[str]:
    return {"/" + t.lstrip("/") for t in topics}


def _clock_s(data: bytes) -> float | None:
    """The time in a CDR ``rosgraph_msgs/Clock`` (4-byte encapsulation, then sec and
    nanosec), s; None if it is not one."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from("<iI" if data[1] else ">iI", data, 4)
    return sec + nsec * 1e-9


def _without_copies(items: list[Item], channel_of: list[int]) -> tuple[list[Item], dict]:
    """``items`` without the copies of a recording merged twice into one file (the
    analysis's rule, :func:`~blimp_snn_core.records.flights.drop_copies`), and the count
    left out per topic: replayed, every message went out twice."""
    by_topic: dict[str, dict[int, list[int]]] = {}
    for k, (it, ch) in enumerate(zip(items, channel_of, strict=True)):
        by_topic.setdefault(it.topic, {}).setdefault(ch, []).append(k)
    gone: set[int] = set()
    copies: dict[str, int] = {}
    for topic, chans in by_topic.items():
        if len(chans) < 2:
            continue
        idx = list(chans.values())
        keep = drop_copies([[(items[k].log_ns, items[k].data) for k in ks] for ks in idx])
        out = {k for ks, flags in zip(idx, keep, strict=True)
               for k, ok in zip(ks, flags, strict=True) if not ok}  # fmt: skip
        if out:
            gone |= out
            copies[topic] = len(out)
    if not gone:
        return items, copies
    return [it for k, it in enumerate(items) if k not in gone], copies


def load_recording(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Recording:
    """Every wanted message as raw bytes in log-time order; damage is reported, not fatal.

    Read through :func:`~blimp_snn_core.records.bag.read_records`, the same reader as the
    analysis: a CRC-corrupt chunk is skipped and later chunks still replayed, a torn tail
    ends the read, and ``damage`` is the report's one-line description.
    """
    path = Path(path)
    check_header(path)  # a FlightError (a RecordError, like ReplayError) for a foreign file
    wanted = None if topics is None else _normalise(topics)
    items: list[Item] = []
    types: dict[str, str] = {}
    qos: dict[str, dict[str, Any]] = {}
    report = ReadReport(path)
    first = FirstFlight()
    skipped: dict[str, str] = {}
    other: dict[tuple[str, str], int] = {}
    channel_of: list[int] = []
    for schema, channel, message in read_records(path, report=report):
        topic = "/" + channel.topic.lstrip("/")
        if wanted is not None and topic not in wanted:
            continue
        clock_s = _clock_s(message.data) if topic == "/clock" else None
        if not first.keep(int(message.log_time), topic, clock_s):  # (sorted below)
            continue
        if channel.message_encoding != "cdr" or schema is None:
            if wanted is not None:
                raise ReplayError(f"{path}: {topic} is not ROS 2 CDR; cannot republish it")
            skipped.setdefault(topic, "not ROS 2 CDR")
            continue
        if topic not in types:
            row = contract.lookup(topic)
            want = None if row is None else row.type.replace("/msg/", "/")
            if want is not None and schema.name.replace("/msg/", "/") != want:
                other[(topic, schema.name)] = other.get((topic, schema.name), 0) + 1
                continue
            types[topic] = schema.name
            qos[topic] = topic_qos(topic, dict(channel.metadata))
        elif schema.name != types[topic]:  # (a publisher of one type can carry only it)
            other[(topic, schema.name)] = other.get((topic, schema.name), 0) + 1
            continue
        items.append(Item(int(message.log_time), topic, schema.name, bytes(message.data)))
        channel_of.append(channel.id)
    items, copies = _without_copies(items, channel_of)
    damage = report.describe()
    notes = [n for n in [first.note()] if n]
    if copies:
        notes.append(f"{sum(copies.values())} messages recorded twice (the same bytes on "
                     f"another channel: recordings merged into one file) republished once, "
                     f"on {', '.join(copies)}")  # fmt: skip
    notes += [f"{t}: not republished ({why})" for t, why in skipped.items()]
    notes += [f"{t}: {n} {ty} messages not republished (the topic is replayed as "
              f"{types.get(t, 'the contract type')}; one publisher carries one type)"
              for (t, ty), n in other.items()]  # fmt: skip
    if wanted is not None:
        missing = sorted(wanted - set(types))
        if missing:
            raise ReplayError(
                f"{path}: topic(s) {', '.join(missing)} not in the recording (it has: "
                f"{', '.join(sorted(types)) or 'none of the asked ones'})"
            )
    if not items:
        raise ReplayError(f"{path}: no messages to replay")
    items.sort(key=lambda m: m.log_ns)
    return Recording(path, items, types, qos, damage, notes)


# ---------------------------------------------------------------------------------------------
# Timing (no rclpy)
# ---------------------------------------------------------------------------------------------


@dataclass
class Event:
    """Something to publish at recording time ``t_ns``: a message, or a /clock tick (None)."""

    t_ns: int
    item: Item | None


def events(
    items: list[Item], *, clock_period_ns: int | None, loop: bool = False
) -> Iterable[Event]:
    """The replay's events in order: messages, /clock ticks between them, passes for --loop.

    Clock ticks (``item`` None) come at every ``clock_period_ns`` from the first message and
    at each message whose time passes the last tick; each pass of ``loop`` is shifted by the
    span plus one period, so time never goes back.
    """
    t0 = items[0].log_ns
    span = items[-1].log_ns - t0
    shift = 0
    last_clock = None
    while True:
        next_tick = t0 + shift
        for it in items:
            t = it.log_ns + shift
            if clock_period_ns:
                while next_tick < t:
                    yield Event(next_tick, None)
                    last_clock = next_tick
                    next_tick += clock_period_ns
                if last_clock is None or t > last_clock:
                    yield Event(t, None)
                    last_clock = t
                    next_tick = max(next_tick, t + clock_period_ns)
            yield Event(t, it)
        if not loop:
            return
        shift += span + (clock_period_ns or 1_000_000)


def play(
    evs: Iterable[Event],
    *,
    rate: float,
    publish: Callable[[Item], None],
    publish_clock: Callable[[int], None],
    stop: Callable[[], bool],
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> tuple[int, bool]:
    """Publish each event at its scaled time; return (messages published, whether stopped)."""
    wall0 = t0 = None
    count = 0
    for ev in evs:
        if t0 is None:
            t0, wall0 = ev.t_ns, clock()
        due = wall0 + (ev.t_ns - t0) * 1e-9 / rate
        while True:
            if stop():
                return count, True
            left = due - clock()
            if left <= 0:
                break
            sleep(min(left, SLICE_S))
        if ev.item is None:
            publish_clock(ev.t_ns)
        else:
            publish(ev.item)
            count += 1
    return count, stop()
