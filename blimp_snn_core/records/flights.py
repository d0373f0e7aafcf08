"""Recorded flights (MCAP) as time series on the control tick, without a ROS install.

Reads our recorder's files and ``ros2 bag record`` MCAP files alike (profile ``ros2``,
``ros2msg`` schemas, ``cdr``; topics with or without a leading slash) through
:func:`blimp_snn_core.records.bag.read_messages`, which decodes with mcap-ros2-support: importing
this module loads no rclpy.

Rules, so every user gets the same numbers from the same file:

* **Time**: the log (receive) time. Our recorder runs on sim time, so that is the
  simulator's clock. ``ros2 bag record`` without ``--use-sim-time`` logs wall time; when such
  a file holds ``/clock`` and the two disagree (by > 0.5 s), log times are mapped to sim time
  through the recorded ``/clock``. Time 0 is the first setpoint message: the scenario's start.
* **Grid**: the controller's tick: the ``period_s`` its ``/diagnostics`` status gives (our
  controller node's; more than one in the file, a restart with another ``dt_s`` or two
  controllers, is noted and none is taken), else :func:`tick_period` of
  ``controller/error``, else of ``motor_command``, else 0.1 s; every signal is sampled
  on it by zero-order hold (the latest sample at or before the tick), as the controller
  itself sees its inputs.
* **Missed ticks**: the controller publishes one ``motor_command`` a tick (0 V on a refused
  one), so fewer than :data:`ANSWERED_SHARE` of the grid's ticks get a note with the count
  (``analyze`` and ``blimp-snn sim`` print the notes): ticks the controller did not run.
* **Altitude**: ``sim/altitude`` (the simulator's true altitude) when recorded, else
  ``range`` (the lidar; readings outside the message's [min_range, max_range] or non-finite
  are dropped and counted). :attr:`Flight.altitude_source` says which.
* **Controller mode** (how runs are grouped): the ``mode`` value of the controller's
  ``/diagnostics`` status; else the set of ``controller/<term>`` topics (p+i+d: pid, p+d: pd,
  snn_pd: snn_pd, p+d+snn_i: pd_snn_i, snn_pd+snn_i: snn_full); else a mode name in the file
  name (``sim_pid.mcap``); else ``unknown``. :attr:`Flight.controller_source` says which.
* **Damage**: a file cut short (recorder killed) is read up to its last complete chunk; a
  chunk that fails its CRC is skipped and the rest read through the summary's chunk index;
  a file that only lacks its summary is read whole. :attr:`Flight.damage` says which, with
  the lost log-time intervals and message counts (all topics), see
  :meth:`blimp_snn_core.records.bag.ReadReport.describe`. A file that is not a ROS 2 MCAP at all,
  or lacks the setpoint or any altitude, raises :class:`FlightError` naming the file and the topics.
"""

from __future__ import annotations

import math
import os
import re
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.errors import RecordError
from blimp_snn_core.gate import reset_pieces
from blimp_snn_core.records import bag, contract
from blimp_snn_core.records.contract import MODES, TERMS

MCAP_MAGIC = bag.MCAP_MAGIC
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DEFAULT_DT_S = 0.1
MAX_PERIOD_S = 10.0
"""Largest controller period taken from a recording's diagnostics, s (a sanity bound)."""
ANSWERED_SHARE = 0.98
"""Fewer commands than this share of the control ticks gets a note (:func:`load_flight`)."""
CLOCK_MISMATCH_S = 0.5
RESTART_BACK_S = 1.0
"""Log time going back by more than this, in file (receive) order, starts another flight
in the same file (:class:`FirstFlight`); smaller steps back are reordering between topics."""

SETPOINT, RANGE, ALTITUDE = contract.SETPOINT, contract.RANGE, contract.SIM_ALTITUDE
COMMAND, ERROR = contract.COMMAND, contract.ERROR
CLOCK, DIAGNOSTICS = contract.CLOCK.lstrip("/"), contract.DIAGNOSTICS.lstrip("/")
TOPICS = tuple(t.key for t in contract.TOPICS)
"""Every contract topic, by :attr:`~.contract.Topic.key` (no leading slash)."""
TERM_MODES = {
    frozenset("pid"): "pid",
    frozenset("pd"): "pd",
    frozenset({"snn_pd"}): "snn_pd",
    frozenset({"p", "d", "snn_i"}): "pd_snn_i",
    frozenset({"snn_pd", "snn_i"}): "snn_full",
}


class FlightError(RecordError):
    """A recording cannot be analysed; the message names the file and what is wrong."""


@dataclass
class Signal:
    """Raw samples of one topic: times (s, on the flight's time axis) and values."""

    t: np.ndarray
    v: np.ndarray

    def hold(self, grid: np.ndarray, before: float = math.nan) -> np.ndarray:
        """Zero-order hold: the latest sample at or before each grid time."""
        if self.t.size == 0:
            return np.full(grid.size, before)
        idx = np.searchsorted(self.t, grid + 1e-9, side="right") - 1
        out = self.v[np.clip(idx, 0, None)].astype(np.float64)
        out[idx < 0] = before
        return out

    def nearest(self, grid: np.ndarray, tol: float) -> np.ndarray:
        """The sample nearest each grid time if within ``tol``, else NaN."""
        out = np.full(grid.size, math.nan)
        if self.t.size == 0:
            return out
        right = np.clip(np.searchsorted(self.t, grid), 0, self.t.size - 1)
        left = np.clip(right - 1, 0, None)
        j = np.where(np.abs(self.t[left] - grid) <= np.abs(self.t[right] - grid), left, right)
        ok = np.abs(self.t[j] - grid) <= tol
        out[ok] = self.v[j[ok]]
        return out


@dataclass
class Flight:
    """One recorded run on the control tick; see the module doc for every rule."""

    path: Path
    t: np.ndarray
    """Tick times, s from the first setpoint."""
    dt: float
    reference: np.ndarray
    altitude: np.ndarray
    command: np.ndarray
    terms: dict[str, np.ndarray]
    boundaries: np.ndarray
    """Tick indices where a setpoint step starts (0 first)."""
    h0: float
    altitude_source: str
    controller: str
    controller_source: str
    time_base: str
    messages: int
    signals: dict[str, Signal] = field(default_factory=dict)
    """Raw samples by contract topic name (no leading slash), times on the same axis as t."""
    damage: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.name

    def error_signal(self) -> tuple[np.ndarray, np.ndarray, str]:
        """The controller's error (m) at its ticks: (times, errors, where it came from).

        ``controller/error`` is exactly what the controller stepped on (one message per tick
        it flew; refused ticks publish none). Without it: setpoint - range at the command
        times (else on the grid), the lidar reading the controller would have seen, never the
        true altitude.
        """
        if ERROR in self.signals and self.signals[ERROR].t.size >= 2:
            s = self.signals[ERROR]
            return s.t, s.v, "controller/error"
        if RANGE in self.signals and self.signals[RANGE].t.size >= 2:
            cmd = self.signals.get(COMMAND)
            ticks = cmd.t if cmd is not None and cmd.t.size >= 2 else self.t
            ticks = ticks[ticks >= 0.0]  # the controller's ticks, from the first setpoint on
            e = self.signals[SETPOINT].hold(ticks) - self.signals[RANGE].hold(ticks)
            ok = np.isfinite(e)
            return ticks[ok], e[ok], "altitude_setpoint - range"
        raise FlightError(
            f"{self.path}: no error signal: needs controller/error, or range with "
            f"altitude_setpoint (found: {', '.join(sorted(self.signals)) or 'no topics'})"
        )


    def command_at_ticks(self, t: np.ndarray, source: str) -> tuple[np.ndarray, str]:
        """The command flown at each error tick (V; NaN where unknown) and how it was paired.

        The controller publishes one ``motor_command`` and one ``controller/error`` per tick
        it flies, so with equal counts the k-th of each belong together (DDS keeps each
        topic's order; receive times across topics jitter by more than half a tick under
        load). Otherwise (refused ticks publish a command only) the nearest command within
        half a tick is taken. The controller's last command when it stops is 0 V with no
        error of its own (it zeroes the motor on SIGINT/SIGTERM): one 0 V command more than
        errors, at the end, still pairs in order.
        """
        cmd = self.signals.get(COMMAND)
        if cmd is None:
            return np.full(t.size, math.nan), "motor_command not recorded"
        if source == "controller/error" and cmd.v.size == t.size:
            return cmd.v.copy(), "paired in order (one command per error)"
        if source == "controller/error" and cmd.v.size == t.size + 1 and t.size and (
                cmd.v[-1] == 0.0 and cmd.t[-1] >= t[-1]):  # (the stop's 0 V, last)
            return cmd.v[:-1].copy(), "paired in order (one command per error; the stop's 0 V)"
        return cmd.nearest(t, self.dt / 2), "nearest in time (within half a tick)"


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------


def check_header(path: Path) -> None:
    """Refuse what is not a ROS 2 MCAP before reading it: a clear error naming the file."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except FileNotFoundError:
        raise FlightError(f"{path}: no such file") from None
    except IsADirectoryError:
        files = bag_files(path)
        if files and len(files) > 1:
            raise FlightError(
                f"{path}: is a rosbag2 bag split into {len(files)} files "
                f"({', '.join(files)}); blimp-snn reads one file at a time, and each holds "
                "only its part of the flight: record without splitting (no "
                "--max-bag-size/--max-bag-duration), or pass one file for its part"
            ) from None
        raise FlightError(
            f"{path}: is a folder; pass the .mcap file inside it ("
            + (f"{path / files[0]}" if files else "rosbag2 writes <bag>/<bag>_0.mcap") + ")"
        ) from None
    except OSError as exc:
        raise FlightError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not head.startswith(MCAP_MAGIC):
        what = "a PNG image" if head.startswith(PNG_MAGIC) else (
            "empty" if not head else f"starts with {head[:8]!r}")
        raise FlightError(f"{path}: not an MCAP file ({what}); pass a recording (.mcap)")
    from mcap.records import Header
    from mcap.stream_reader import StreamReader

    try:
        with open(path, "rb") as f:
            header = next(iter(StreamReader(f).records), None)
    except Exception as exc:  # any parse failure of the first record is a foreign file
        raise FlightError(f"{path}: MCAP header unreadable ({type(exc).__name__}: {exc})") from None
    if not isinstance(header, Header):
        raise FlightError(f"{path}: MCAP without a header record; not a recording we can read")
    if header.profile != "ros2":
        raise FlightError(
            f"{path}: MCAP profile {header.profile!r}, not 'ros2'; blimp-snn reads ROS 2 "
            "recordings (ros2msg schemas, cdr messages), e.g. from its recorder or ros2 bag record"
        )


def bag_files(folder: Path) -> list[str] | None:
    """The files a rosbag2 bag folder's ``metadata.yaml`` lists, in order; None when the
    folder has no readable one."""
    from blimp_snn_core.inputs import read_yaml

    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        info = read_yaml(meta)
    except Exception:  # (a broken or foreign file: there is no list to give)
        return None
    info = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    files = info.get("relative_file_paths") if isinstance(info, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return files


def split_note(path: Path) -> str | None:
    """A note when ``path`` is one part of a split rosbag2 bag (the rest are not read)."""
    files = bag_files(path.parent)
    if not files or len(files) < 2 or path.name not in files:
        return None
    return (f"this file is part {files.index(path.name) + 1} of {len(files)} of the rosbag2 "
            f"bag {path.parent} (its metadata.yaml): the flight goes on in the other parts, "
            "which are not read, so the step cut by this file's end is short")  # fmt: skip


def _channel_topics(path: Path) -> list[str]:
    """Every channel's topic in the file (for naming what is there when something is missing)."""
    from mcap.records import Channel
    from mcap.stream_reader import StreamReader

    out: list[str] = []
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f).records:
                if isinstance(rec, Channel) and rec.topic not in out:
                    out.append(rec.topic)
    except Exception:  # best effort on a damaged file: list what was readable
        pass
    return out


def _namespace_hint(found: list[str], namespace: str) -> str:
    """``; try --namespace X`` when the setpoint was recorded under another namespace."""
    tail = "/" + SETPOINT
    spaces = sorted({t.lstrip("/")[: -len(tail)] for t in found
                     if t.lstrip("/").endswith(tail)})  # fmt: skip
    spaces = [ns for ns in spaces if ns.strip("/") != namespace.strip("/")]
    if not spaces:
        return ""
    return "; recorded under a namespace? try " + " or ".join(
        f"--namespace {ns}" for ns in spaces)


def _spellings(name: str, namespace: str) -> list[str]:
    ns = namespace.strip("/")
    base = f"{ns}/{name}" if ns and name != CLOCK and name != DIAGNOSTICS else name
    return [base, "/" + base]


class FirstFlight:
    """Keeps a recording's first flight: the messages before time first goes back.

    Why: a recorder left running while the simulation restarts (or while a second
    recording is replayed) writes a second flight whose clock starts again at 0. Sorted by
    log time, as every reader here sorts, the two interleaved into one flight with
    figures from neither (a 15.6 s settle read 50.6 s, 4.6 cm of hold error 20.8 cm), and
    a training set built from it mixed both. The first flight is read and the rest named
    in a note (:meth:`note`); messages are offered in file (= receive) order.

    A restart is one topic's log time going back by more than :data:`RESTART_BACK_S`
    (topics may interleave out of order in a valid MCAP: a writer that buffers a topic
    writes it late, and that is no restart), or ``/clock`` going back by as much (a
    recording on wall time across a simulation restart: its log times keep rising).
    """

    def __init__(self) -> None:
        self.first: int | None = None
        self.tops: dict[str, int] = {}
        """Latest log ns kept, per topic."""
        self.clock_top: float | None = None
        self.cut: tuple[str, float, int] | None = None
        """(what went back, by how many s, the latest log ns kept before it)."""
        self.left_out = 0

    def keep(self, log_ns: int, topic: str = "", clock_s: float | None = None) -> bool:
        """Whether a message at ``log_ns`` (the next in file order) on ``topic`` belongs to
        the first flight; ``clock_s``: the time a ``/clock`` message holds."""
        if self.cut is not None:
            self.left_out += 1
            return False
        top = self.tops.get(topic)
        if top is not None and log_ns < top - RESTART_BACK_S * 1e9:
            latest = max(self.tops.values())
            return self._cut("log time", (latest - log_ns) * 1e-9)
        if clock_s is not None:
            if self.clock_top is not None and clock_s < self.clock_top - RESTART_BACK_S:
                return self._cut("/clock", self.clock_top - clock_s)
            self.clock_top = clock_s if self.clock_top is None else max(self.clock_top, clock_s)
        if self.first is None:
            self.first = log_ns
        self.tops[topic] = log_ns if top is None else max(top, log_ns)
        return True

    def _cut(self, what: str, back_s: float) -> bool:
        self.cut, self.left_out = (what, back_s, max(self.tops.values(), default=0)), 1
        return False

    def note(self) -> str | None:
        """What was left out, for the reader's notes (None: one flight)."""
        if self.cut is None or self.first is None:
            return None
        what, gone, top = self.cut
        at = (top - self.first) * 1e-9
        return (f"{what} goes back by {gone:.1f} s at {at:.1f} s into the recording (a "
                "simulation restarted, or a second run replayed, "
                "while it recorded): the file holds more than one flight; only the first is "
                f"read, the {self.left_out} messages after the jump are left out")  # fmt: skip


def read_topics(
    path: str | os.PathLike[str], names: Iterable[str] = TOPICS, *, namespace: str = "",
    notes: list[str] | None = None, report: bag.ReadReport | None = None,
) -> tuple[dict[str, list[tuple[int, Any]]], int, str | None]:
    """Decoded messages of the wanted contract topics: ``{name: [(log_ns, msg), ...]}``.

    Returns the messages, the number of messages recovered from the file (all topics, as
    the damage note counts them), and the damage note (None for an intact file): see
    :meth:`blimp_snn_core.records.bag.ReadReport.describe`. A channel that cannot be decoded
    raises :class:`~blimp_snn_core.records.bag.BagError` (a :class:`RecordError`, like
    :class:`FlightError`). Only the first flight of a file that holds several is returned
    (:class:`FirstFlight`; its note goes to ``notes``). ``report``: the read's report,
    filled in (its lost chunks, say), for a caller that needs more than the note.

    Messages of another type than the contract's on a topic (two publishers of different
    types) are left out and counted in a note; with none of the contract's type the file
    is refused (:func:`_check_type`). A topic on more than one channel (recordings merged
    into one file, so each message may be there twice) is named in a note.
    """
    from mcap.exceptions import McapError

    path = Path(path)
    check_header(path)
    lookup = {s: n for n in names for s in _spellings(n, namespace)}
    out: dict[str, list[tuple[int, Any]]] = {}
    report = report if report is not None else bag.ReadReport(path)
    first = FirstFlight()
    type_ok: dict[tuple[str, str | None], bool] = {}
    foreign: dict[tuple[str, str], int] = {}
    by_channel: dict[tuple[str, str, int], list[tuple[int, int, Any, bytes]]] = {}
    kept = 0  # (the file-order index of the next kept message)
    try:
        for channel, message, msg in bag.read_decoded(path, list(lookup), report=report):
            topic, name = channel.topic, lookup[channel.topic]
            got = getattr(msg, "_type", None)  # (mcap-ros2's decoded classes: "pkg/Type")
            ok = type_ok.get((name, got))
            if ok is None:
                ok = type_ok[(name, got)] = _type_matches(name, got)
            if not ok:
                foreign[(topic, str(got))] = foreign.get((topic, str(got)), 0) + 1
                continue
            log_ns = message.log_time
            if not first.keep(log_ns, topic, _stamp(msg) if name == CLOCK else None):
                continue
            rows = by_channel.setdefault((name, topic, channel.id), [])
            rows.append((kept, log_ns, msg, message.data))
            kept += 1
    except McapError as exc:
        raise FlightError(f"{path}: unreadable MCAP ({type(exc).__name__}: {exc})") from None
    except (ValueError, IndexError, TypeError, struct.error) as exc:
        raise FlightError(
            f"{path}: a message cannot be decoded ({type(exc).__name__}: {exc}); the file "
            "is damaged or its schemas do not match its messages"
        ) from None
    out = _merge_channels(by_channel, notes)
    for (topic, got), count in foreign.items():
        name = lookup[topic]
        if name not in out:
            _check_type(path, topic, name, got)
        elif notes is not None:
            notes.append(f"{topic}: {count} {got} messages left out (the topic contract's "
                         f"type is {_TYPES[name]}: two publishers of different types)")  # fmt: skip
    for note in (first.note(), split_note(path)):
        if notes is not None and note:
            notes.append(note)
    return out, report.recovered, report.describe()


DUPLICATE_WITHIN_NS = 50_000_000
"""A message on a second channel of a topic, with the same bytes as one on another channel
within this much log time, is the same message recorded twice (:func:`_merge_channels`)."""


def drop_copies(channels: list[list[tuple[int, bytes]]]) -> list[list[bool]]:
    """Which messages of each channel of one topic to keep (``channels``: each channel's
    ``(log ns, bytes)`` in order): a message with the same bytes as one kept on another
    channel within :data:`DUPLICATE_WITHIN_NS` is a copy. The analysis and ``replay``
    both use it. Why: two recordings of one flight merged into one file (two recorders,
    or ``mcap merge``) hold every message twice, on two channels of one topic: a training
    set built from it doubled, the tick spacing read half the controller's period, and a
    replay fed the graph twice. Two publishers whose messages differ all stay."""
    import bisect

    order = sorted(range(len(channels)), key=lambda c: -len(channels[c]))
    keep = [[True] * len(ch) for ch in channels]
    seen: dict[int, list[int]] = {}  # bytes' hash -> sorted log ns of kept messages
    for rank, c in enumerate(order):
        mine: dict[int, list[int]] = {}
        for k, (log_ns, data) in enumerate(channels[c]):
            h = hash(data)
            if rank:
                times = seen.get(h, ())
                j = bisect.bisect_left(times, log_ns - DUPLICATE_WITHIN_NS)
                if j < len(times) and times[j] <= log_ns + DUPLICATE_WITHIN_NS:
                    keep[c][k] = False
                    continue
            mine.setdefault(h, []).append(log_ns)
        for h, times in mine.items():
            seen[h] = sorted([*seen.get(h, ()), *times])
    return keep


def _merge_channels(
    by_channel: dict[tuple[str, str, int], list[tuple[int, int, Any, bytes]]],
    notes: list[str] | None,
) -> dict[str, list[tuple[int, Any]]]:
    """Each contract name's messages in file order, from all its channels, each message
    once (:func:`drop_copies`; bytes are hashed only where a name has several channels)."""
    out: dict[str, list[tuple[int, Any]]] = {}
    names = dict.fromkeys(name for name, _, _ in by_channel)
    copies: dict[str, int] = {}
    several: list[str] = []
    for name in names:
        chans = [(k, v) for k, v in by_channel.items() if k[0] == name]
        if len(chans) == 1:
            out[name] = [(log_ns, msg) for _, log_ns, msg, _ in chans[0][1]]
            continue
        keep = drop_copies([[(log_ns, data) for _, log_ns, _, data in rows]
                            for _, rows in chans])  # fmt: skip
        kept = sorted((row for (_, rows), flags in zip(chans, keep, strict=True)
                       for row, ok in zip(rows, flags, strict=True) if ok),
                      key=lambda r: r[0])  # fmt: skip
        dropped = sum(not ok for flags in keep for ok in flags)
        out[name] = [(log_ns, msg) for _, log_ns, msg, _ in kept]
        topics = ", ".join(sorted({topic for (_, topic, _), _ in chans}))
        if dropped:
            copies[topics] = dropped
        else:
            several.append(topics)
    if notes is not None and copies:
        notes.append(f"{sum(copies.values())} messages recorded twice (the same bytes on "
                     "another channel: recordings merged into one file) read once, on "
                     f"{', '.join(copies)}")  # fmt: skip
    if notes is not None and several:
        notes.append(f"{', '.join(several)}: on more than one channel in this file (two "
                     "writers); every message read")  # fmt: skip
    return out


_TYPES = {t.key: t.type for t in contract.TOPICS}


def _type_matches(name: str, got: str | None) -> bool:
    want = _TYPES.get(name)
    if want is None or not isinstance(got, str):
        return True
    return got.replace("/msg/", "/") == want.replace("/msg/", "/")


def _check_type(path: Path, topic: str, name: str, got: str) -> None:
    """A contract topic recorded with another message type only (another robot's ``range``
    as a Float64, say) cannot be read as ours: say so rather than fail on a missing field."""
    raise FlightError(f"{path}: {topic} holds {got} messages, not {_TYPES[name]} (the topic "
                      "contract, docs/ros.md); record our nodes' topics, or remap")  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Messages -> signals
# ---------------------------------------------------------------------------------------------


def _stamp(msg: Any) -> float:
    s = msg.header.stamp if hasattr(msg, "header") else msg.clock
    return float(s.sec) + float(s.nanosec) * 1e-9


def _time_map(raw: dict[str, list[tuple[int, Any]]], notes: list[str]):
    """log ns -> flight seconds, and the name of the time base used."""
    clock = raw.get(CLOCK, [])
    if len(clock) >= 2:
        log = np.array([n for n, _ in clock], np.float64) * 1e-9
        sim = np.array([_stamp(m) for _, m in clock])
        order = np.argsort(log, kind="stable")
        log, sim = log[order], sim[order]
        if float(np.median(np.abs(log - sim))) > CLOCK_MISMATCH_S:
            notes.append("log times are not sim time: mapped through the recorded /clock")
            return (lambda ns: np.interp(np.asarray(ns, np.float64) * 1e-9, log, sim)), (
                "sim time from the recorded /clock")
        return (lambda ns: np.asarray(ns, np.float64) * 1e-9), "log time (receive time)"
    for name in (RANGE, ALTITUDE):
        pairs = _stamp_pairs(raw.get(name, []))
        if pairs is None:
            continue
        log, stamp, rate = pairs
        if abs(rate - 1.0) > STAMP_RATE_TOLERANCE:
            notes.append(
                f"log times advance at {1 / rate:.3g}x the {name} header stamps and the file "
                "has no /clock (recorded on wall time from a system on simulated time?): "
                f"mapped through the {name} stamps; record /clock too")  # fmt: skip
            return (lambda ns, xp=log, fp=stamp: np.interp(np.asarray(ns, np.float64) * 1e-9,
                                                           xp, fp)), (
                f"sim time from the {name} header stamps")
        break
    return (lambda ns: np.asarray(ns, np.float64) * 1e-9), "log time (receive time)"


STAMP_RATE_TOLERANCE = 0.05
"""Header stamps that advance more than this fraction faster or slower than log times, in a
file without /clock, are another clock (a simulation's, recorded on wall time)."""


def _stamp_pairs(items: list[tuple[int, Any]]):
    """(log s, stamp s, stamp seconds per log second) of a stamped topic, sorted by log
    time; None when the stamps cannot serve as a clock (too few, zero as many publishers
    leave them, going back, or a span too short to measure a rate on)."""
    if len(items) < 10:
        return None
    log = np.array([n for n, _ in items], np.float64) * 1e-9
    stamp = np.array([_stamp(m) for _, m in items])
    order = np.argsort(log, kind="stable")
    log, stamp = log[order], stamp[order]
    if (stamp <= 0).any() or (np.diff(stamp) < -RESTART_BACK_S).any():
        return None
    span_log, span_stamp = log[-1] - log[0], stamp[-1] - stamp[0]
    if span_log < 1.0 or span_stamp < 1.0:
        return None
    return log, stamp, span_stamp / span_log


def _signal(items: list[tuple[int, Any]], to_s, value) -> Signal:
    if not items:
        return Signal(np.zeros(0), np.zeros(0))
    t = to_s([n for n, _ in items])
    v = np.array([value(m) for _, m in items], np.float64)
    order = np.argsort(t, kind="stable")
    return Signal(t[order], v[order])


def _range_signal(items: list[tuple[int, Any]], to_s, notes: list[str]) -> Signal:
    def valid(m: Any) -> bool:
        r = float(m.range)
        lo, hi = float(m.min_range), float(m.max_range)
        return math.isfinite(r) and (not hi > lo or lo <= r <= hi)

    good = [x for x in items if valid(x[1])]
    if len(good) < len(items):
        notes.append(f"range: {len(items) - len(good)} invalid readings dropped")
    return _signal(good, to_s, lambda m: m.range)


def _own_statuses(items: list[tuple[int, Any]], namespace: str = "") -> list[Any]:
    """The /diagnostics statuses of this flight's nodes, in order. Our nodes name their
    status with the node's full name (``blimp1/controller``; ``controller`` at the root):
    /diagnostics is one absolute topic, so two blimps in two namespaces share it, and the
    recording of one read ``pid -> pd -> pid ...`` as one controller changing mode. Files
    whose statuses carry no namespace (recorded before the names did) are read whole."""
    ns = namespace.strip("/")
    every = [st for _, arr in items for st in arr.status]
    if ns and not any("/" in st.name for st in every):
        return every  # (an old file: statuses named without their namespace)
    return [st for st in every if st.name.rpartition("/")[0] == ns]


def _mode_from_diagnostics(items: list[tuple[int, Any]], namespace: str = "") -> list[str]:
    modes: list[str] = []
    for st in _own_statuses(items, namespace):
        for kv in st.values:
            if kv.key == "mode" and kv.value in MODES and (not modes or modes[-1] != kv.value):
                modes.append(kv.value)
    return modes


def _periods_from_diagnostics(items: list[tuple[int, Any]], namespace: str = "") -> list[float]:
    """The controller's own tick periods (``period_s`` beside ``mode`` in its status), s,
    each once, in the order first seen: more than one means a restart with another
    ``dt_s``, or two controllers."""
    periods: list[float] = []
    for st in _own_statuses(items, namespace):
        kv = {k.key: k.value for k in st.values}
        if "mode" not in kv or "period_s" not in kv:
            continue
        try:
            p = float(kv["period_s"])
        except ValueError:
            continue
        if 0.0 < p <= MAX_PERIOD_S and p not in periods:
            periods.append(p)
    return periods


def _controller(path: Path, raw, terms: Iterable[str], notes: list[str],
                namespace: str = "") -> tuple[str, str]:  # fmt: skip
    modes = _mode_from_diagnostics(raw.get(DIAGNOSTICS, []), namespace)
    if modes:
        if len(set(modes)) > 1:
            notes.append(f"controller mode changed during the run: {' -> '.join(modes)}")
            return "->".join(modes), "/diagnostics (mode changed)"
        return modes[0], "/diagnostics mode"
    mode = TERM_MODES.get(frozenset(terms))
    if mode:
        return mode, "controller/<term> topics"
    for token in sorted(MODES, key=len, reverse=True):
        if re.search(rf"(^|[^a-z]){token}([^a-z]|$)", path.stem.lower()):
            return token, "file name"
    return "unknown", "not recorded (no /diagnostics mode, terms or mode in the file name)"


def tick_period(t: np.ndarray) -> tuple[float, float]:
    """(grid period, measured mean tick spacing) from tick times, s.

    Receive times jitter by tens of ms (sim time at 10x, DDS delivery), and a timer on sim
    time fires late or skips ticks, so the mean spacing over gap-free stretches is the
    measure. Within 25 % of the project's 0.1 s the grid is 0.1 s (the rate the nets are
    trained for: each recorded error is still one controller step); otherwise the
    recording is of another rate and the grid is its mean spacing, rounded to 1 ms.
    """
    d = np.diff(t)
    d = d[d < 1.0]
    if d.size == 0:
        return DEFAULT_DT_S, math.nan
    mean = float(np.mean(d))
    if abs(mean - DEFAULT_DT_S) <= 0.25 * DEFAULT_DT_S:
        return DEFAULT_DT_S, mean
    return (round(mean, 3) or DEFAULT_DT_S), mean


def load_flight(path: str | os.PathLike[str], *, namespace: str = "") -> Flight:
    """Read a recording into a :class:`Flight` (see the module doc for the rules)."""
    path = Path(path)
    notes: list[str] = []
    report = bag.ReadReport(path)
    raw, count, damage = read_topics(path, namespace=namespace, notes=notes, report=report)
    missing = [n for n in (SETPOINT,) if not raw.get(n)]
    if not raw.get(ALTITUDE) and not raw.get(RANGE):
        missing.append(f"{ALTITUDE} or {RANGE}")
    if missing:
        found = _channel_topics(path)
        raise FlightError(
            f"{path}: missing topic(s) {', '.join(missing)}"
            + (f" (namespace {namespace!r})" if namespace else "")
            + f"; the file has: {', '.join(found) or 'no topics'}"
            + (f" [{damage}]" if damage else "")
            + "".join(f"; {n}" for n in notes if "only the first is read" in n)
            + _namespace_hint(found, namespace)
        )
    to_s, time_base = _time_map(raw, notes)
    signals: dict[str, Signal] = {}
    for name in (SETPOINT, COMMAND, ERROR, *(f"controller/{t}" for t in TERMS)):
        if raw.get(name):
            signals[name] = _signal(raw[name], to_s, lambda m: m.data)
    if raw.get(ALTITUDE):
        signals[ALTITUDE] = _signal(raw[ALTITUDE], to_s, lambda m: m.point.z)
    # Non-finite values (another publisher's: our nodes publish none) are dropped and counted,
    # on every signal: a NaN error made the re-evaluated PID NaN for the rest of the flight
    # and a dataset train refused; a NaN altitude made an 8 cm overshoot read 0 (max(0, nan)).
    for name, sig in list(signals.items()):
        finite = np.isfinite(sig.v)
        if not finite.all():
            notes.append(f"{name}: {int((~finite).sum())} non-finite values dropped")
            signals[name] = Signal(sig.t[finite], sig.v[finite])
    if signals[SETPOINT].t.size == 0:
        raise FlightError(f"{path}: {SETPOINT} has no finite value")
    if raw.get(RANGE):
        signals[RANGE] = _range_signal(raw[RANGE], to_s, notes)
    alt_name = ALTITUDE if ALTITUDE in signals else RANGE
    if signals[alt_name].t.size == 0:
        raise FlightError(f"{path}: {alt_name} has no valid readings")
    alt_source = "sim/altitude (true altitude)" if alt_name == ALTITUDE else "range (lidar)"

    ticked = [signals[n] for n in (ERROR, COMMAND) if n in signals and signals[n].t.size > 2]
    tick_src = ticked[0] if ticked else None
    dt, mean = tick_period(tick_src.t) if tick_src is not None else (DEFAULT_DT_S, math.nan)
    own = _periods_from_diagnostics(raw.get(DIAGNOSTICS, []), namespace)
    if len(own) == 1:  # the controller said its period: a sparse recording missed ticks
        dt = own[0]
    elif own:  # which one is this flight's is not in the file: the spacing decides
        notes.append(
            "controllers reported more than one period_s in /diagnostics "
            f"({', '.join(f'{p:g}' for p in own)} s: a restart with another dt_s, or two "
            f"controllers); the grid follows the command spacing, {dt:g} s"
        )
    if mean > 1.05 * dt:
        notes.append(f"controller ticks every {mean:.3f} s on average ({dt:g} s nominal): "
                     "ticks came late or were skipped")  # fmt: skip
    elif mean < 0.95 * dt:
        notes.append(f"controller ticks every {mean:.3f} s on average ({dt:g} s nominal): "
                     "more often than its period, so this file's time is not the "
                     "controller's clock (a simulation recorded on wall time without "
                     "/clock?), or a message was recorded twice")  # fmt: skip
    t0 = float(signals[SETPOINT].t[0])
    t_end = max(float(s.t[-1]) for s in signals.values() if s.t.size)
    n = math.floor((t_end - t0) / dt + 1e-6) + 1
    if n < 2:
        raise FlightError(f"{path}: less than two control ticks after the first setpoint")
    c = signals[COMMAND].t if COMMAND in signals else np.empty(0)
    c = c[c >= t0 - 0.5 * dt]
    if c.size >= 2:  # (over the controller's own span: it may start late or stop early)
        start = max(t0, c[0])
        ticks = math.floor((c[-1] - start) / dt + 0.5) + 1
        for chunk in report.lost:  # (its ticks were answered, in a chunk the file lost)
            a, b = (float(x) for x in to_s([chunk.start_ns, chunk.end_ns]))
            ticks -= round(max(0.0, min(b, c[-1]) - max(a, start)) / dt)
        if c.size < ANSWERED_SHARE * ticks:
            notes.append(
                f"motor_command at {c.size} of the {ticks} control ticks from its first to "
                f"its last ({math.floor(1000 * c.size / ticks) / 10:g}%; the controller "
                "sends one a tick, 0 V on a refused one): it missed ticks (a paced "
                "simulation running ahead of the loop, or a stalled node)"
            )
    abs_grid = t0 + np.arange(n) * dt
    ref = signals[SETPOINT].hold(abs_grid)
    alt = signals[alt_name].hold(abs_grid, before=float(signals[alt_name].v[0]))
    cmd = signals[COMMAND].hold(abs_grid, before=0.0) if COMMAND in signals else np.full(n, np.nan)
    if COMMAND not in signals:
        notes.append("motor_command not recorded: control effort is not available")
    terms = {t: signals[f"controller/{t}"].hold(abs_grid, before=0.0)
             for t in TERMS if f"controller/{t}" in signals}  # fmt: skip
    bounds = np.concatenate([[0], np.flatnonzero(np.abs(np.diff(ref)) > 1e-9) + 1])
    mode, mode_src = _controller(path, raw, terms, notes, namespace)
    for s in signals.values():  # one time axis for all: 0 at the first setpoint
        s.t = s.t - t0
    return Flight(
        path=path, t=abs_grid - t0, dt=dt, reference=ref, altitude=alt, command=cmd,
        terms=terms, boundaries=bounds, h0=float(alt[0]), altitude_source=alt_source,
        controller=mode, controller_source=mode_src, time_base=time_base, messages=count,
        signals=signals, damage=damage, notes=notes,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Training datasets from flights
# ---------------------------------------------------------------------------------------------

SEGMENT_S = 115.0
"""Training sequences are cut to the authors' 115 s files (blimp_snn_core.dataset.TRAIN_S)."""
MIN_SEGMENT_S = 20.0
TEST_FRACTION = 0.2


def dataset_from_flights(
    paths: list[str | os.PathLike[str]],
    *,
    kind: str = "pd",
    segment_s: float = SEGMENT_S,
    test_fraction: float = TEST_FRACTION,
    namespace: str = "",
) -> tuple[Any, list[str]]:
    """A training dataset (:class:`blimp_snn_core.dataset.Dataset`) from recorded flights.

    The error is what each controller stepped on (:meth:`Flight.error_signal`); the target is
    :func:`blimp_snn_core.dataset.targets` of it, computed over each gap-free piece before
    cutting, so a segment's first derivative is not a false kick. Split: with two or more
    flights the last one is the test set (whole: a flight the nets never saw, like the
    paper's separate test file); with one flight its last ``test_fraction`` is. Training
    pieces are cut into ``segment_s`` sequences; shorter rests of at least 20 s are kept.
    Returns the dataset and notes (damage, dropped pieces) to print.
    """
    from blimp_snn_core.dataset import KINDS, Dataset, Sequence, target_gains, targets
    from blimp_snn_core.errors import ConfigError

    if kind not in KINDS:
        raise ConfigError("--kind", None, f"{kind!r} is not one of {', '.join(KINDS)}")
    if not paths:
        raise ConfigError("dataset from-mcap", None, "pass at least one recorded flight (.mcap)")
    if not 0.0 < test_fraction < 1.0:
        raise ConfigError("--test-fraction", None, f"{test_fraction}: must be in (0, 1)")
    if not (math.isfinite(segment_s) and segment_s >= MIN_SEGMENT_S):  # NaN fails both tests
        raise ConfigError(
            "--segment", None, f"{segment_s} s: must be a finite number >= {MIN_SEGMENT_S:g} s"
        )
    flights = [load_flight(p, namespace=namespace) for p in paths]
    dts = {f.dt for f in flights}
    if len(dts) > 1:
        raise ConfigError(
            "dataset from-mcap", None,
            f"flights have different control periods ({', '.join(f'{d:g} s' for d in dts)}); "
            "a dataset needs one",
        )  # fmt: skip
    dt = dts.pop()
    notes: list[str] = []
    train: list[Any] = []
    test: list[Any] = []
    for k, f in enumerate(flights):
        if f.damage:
            notes.append(f"{f.path}: {f.damage}")
        notes += [f"{f.path}: {n}" for n in f.notes]  # (missed ticks, dropped readings ...)
        t, e, src = f.error_signal()
        is_test = len(flights) > 1 and k == len(flights) - 1
        pieces = [(start, piece, targets(kind, piece)) for start, piece in reset_pieces(t, e)]
        base = {"source": f"mcap:{f.path.name}", "path": str(f.path), "error": src,
                "controller": f.controller}  # fmt: skip
        if is_test:
            test += [Sequence(p, g, {**base, "t_start_s": round(s0, 3), "split": "last flight"})
                     for s0, p, g in pieces]  # fmt: skip
            continue
        if len(flights) == 1 and pieces:  # hold out the end of the flight
            s0, p, g = pieces[-1]
            n_test = min(p.size, round(sum(x.size for _, x, _ in pieces) * test_fraction))
            cut = p.size - n_test
            test.append(Sequence(p[cut:], g[cut:], {
                **base, "t_start_s": round(s0 + cut * dt, 3),
                "split": f"last {test_fraction:.0%} of the flight"}))  # fmt: skip
            pieces[-1] = (s0, p[:cut], g[:cut])
        n_seg = max(1, round(segment_s / dt))
        for s0, p, g in pieces:
            for a in range(0, p.size, n_seg):
                seg, tgt = p[a : a + n_seg], g[a : a + n_seg]
                if seg.size * dt < MIN_SEGMENT_S:
                    notes.append(f"{f.path}: left out {seg.size * dt:.1f} s at "
                                 f"t = {s0 + a * dt:.1f} s (< {MIN_SEGMENT_S:g} s)")  # fmt: skip
                    continue
                train.append(Sequence(seg, tgt, {**base, "t_start_s": round(s0 + a * dt, 3)}))
    test = [q for q in test if q.error.size >= 2]  # a dataset refuses shorter sequences
    if not train or not test:
        raise ConfigError(
            "dataset from-mcap", None,
            f"got {len(train)} training and {len(test)} test sequences from {len(flights)} "
            f"flight(s); need at least one of each (fly longer, or add flights)",
        )  # fmt: skip
    tg = target_gains(kind)
    meta = {
        "source": "mcap",
        "seed": None,
        "count": len(train),
        "flights": [str(f.path) for f in flights],
        "split": "last flight" if len(flights) > 1 else f"last {test_fraction:.0%} of the flight",
        "segment_s": segment_s,
        "target": {"controller": "PD" if kind == "pd" else "I",
                   "gains_v": {"kp": tg.kp, "ki": tg.ki, "kd": tg.kd},
                   "derivative_window": tg.derivative_window, "u_max_v": tg.u_max,
                   "i_clamp_v": tg.i_clamp},
    }
    return Dataset(kind, dt, train, test, meta), notes
