"""ROS 2 messages to and from MCAP, in rosbag2's conventions, so ``ros2 bag info`` opens our runs.

What rosbag2 (Jazzy, ``rosbag2_storage_mcap``) writes and so do we:

- header profile ``ros2``; one schema per message type, named ``pkg/msg/Type``, encoding
  ``ros2msg``, whose data is the type's ``.msg`` file followed by every dependency once,
  depth first in sorted order, each after an 80-``=`` line and ``MSG: pkg/Type``
  (:func:`message_definition`, read from the installed interface files, never hand-written);
- one channel per topic (fully qualified name), message encoding ``cdr`` (the bytes ROS put
  on the wire), metadata ``offered_qos_profiles`` (the publishers' QoS as rosbag2's YAML,
  :func:`offered_qos_yaml`) and ``topic_type_hash`` (``RIHS01_...``, :func:`type_hash`);
- log time = publish time = receive time, integer nanoseconds.

Crash safety: the open chunk is closed and handed to the OS once ``flush_period_s`` (default
0.5 s) has passed since the last flush, checked on every write and by
:meth:`BagWriter.maybe_flush` (the recorder calls it every half period), so a SIGKILL loses at
most 1.5 flush periods (0.75 s) of data; :func:`read_messages` reads such a file (no summary,
torn last chunk) up to its last complete chunk. ``fsync=True`` also survives a power cut.

Damage on reading (:func:`read_records`): a chunk with a bad CRC is skipped and the rest read
through the summary's chunk index; :class:`ReadReport` names the lost log-time interval and
message count, and tells a cut file from one that only lacks its summary.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import struct
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from importlib.util import find_spec
from pathlib import Path
from typing import IO, Any, NamedTuple

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Message,
    MessageIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

from blimp_snn_core.errors import RecordError

try:  # only present when zstd chunks can be read at all
    from zstandard import ZstdError
except ImportError:  # pragma: no cover - zstandard ships with mcap's usual installs
    ZstdError = McapError

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = f"blimp-snn {LIBRARY_IDENTIFIER}"
SEPARATOR = "=" * 80
MCAP_MAGIC = b"\x89MCAP0\r\n"
DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_FLUSH_PERIOD_S = 0.5
COMPRESSIONS = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                "zstd": CompressionType.ZSTD}

_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string"
    .split()
)
# rosbag2's own pattern for field types in a .msg (local_message_definition_source.cpp), so
# our dependency lists match the ones it writes.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_TYPE_NAME = re.compile(r"^([a-zA-Z]\w*)/(?:(msg|srv|action)/)?([a-zA-Z]\w*)$")


class BagError(RecordError):
    """An MCAP file cannot be written or read; the message names the file or type and a fix."""


class UnknownCompression(McapError):
    """A chunk compressed with a method mcap cannot undo. Why a class: mcap's
    ``breakup_chunk`` reads such a chunk as uncompressed, and the CRC then fails, so the
    loss would be reported as corruption."""


READABLE_COMPRESSIONS = frozenset({"", "none", "zstd", "lz4"})


class BagMessage(NamedTuple):
    """One recorded message: the channel's topic, the decoded message, the receive time."""

    topic: str
    message: Any
    log_time_ns: int


# ---------------------------------------------------------------------------------------------
# Type information from the installed interface packages
# ---------------------------------------------------------------------------------------------


def type_name(msg_type: type | str) -> str:
    """``pkg/msg/Type`` for a message class or any spelling of its name (``pkg/Type`` too)."""
    if not isinstance(msg_type, str):
        return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"
    m = _TYPE_NAME.match(msg_type)
    if m is None:
        raise BagError(f"{msg_type!r} is not a ROS message type name; write it as pkg/msg/Type")
    return f"{m[1]}/{m[2] or 'msg'}/{m[3]}"


def _prefixes(package: str) -> list[Path]:
    """Install prefixes that may hold ``share/<package>``: ament's, the package's own, ours.

    The PyPI wheels install interface files under ``<venv>/share`` without setting
    ``AMENT_PREFIX_PATH``; an apt install sets it. Both put the Python package at
    ``<prefix>/lib/pythonX.Y/site-packages/<package>``.
    """
    out = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    spec = find_spec(package)
    if spec is not None and spec.origin:
        out.append(Path(spec.origin).resolve().parents[4])
    out.append(Path(sys.prefix))
    return out


def _interface_file(name: str, suffix: str) -> Path:
    pkg, ns, typ = type_name(name).split("/")
    tried = []
    for prefix in _prefixes(pkg):
        path = prefix / "share" / pkg / ns / f"{typ}{suffix}"
        if path.is_file():
            return path
        tried.append(str(path))
    raise BagError(
        f"{name}: no {suffix} interface file found (looked in {', '.join(tried)}); "
        "install the message package or set AMENT_PREFIX_PATH"
    )


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m[1]
        if t not in _PRIMITIVES:
            deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def message_definition(msg_type: type | str) -> str:
    """The full ``ros2msg`` text rosbag2 stores as a schema: the type, then each dependency."""
    root = type_name(msg_type)
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"{root}: message definitions nest too deep (a cycle?)")
        text = _interface_file(name, ".msg").read_text(encoding="utf-8")
        for dep in _dependencies(text, name.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                text += f"\n{SEPARATOR}\nMSG: {dep}\n" + append(dep, depth - 1)
        return text

    return append(root, 50)


def type_hash(msg_type: type | str) -> str | None:
    """The type's ``RIHS01_...`` hash from its installed type description, None if absent.

    rosbag2 takes the hash from the publisher's endpoint info; this is the same value (rosidl
    writes it next to the .msg file), available before any publisher exists.
    """
    name = type_name(msg_type)
    try:
        desc = json.loads(_interface_file(name, ".json").read_text(encoding="utf-8"))
    except (BagError, OSError, ValueError):
        return None
    for entry in desc.get("type_hashes", []):
        if entry.get("type_name") == name:
            return entry.get("hash_string")
    return None


_POLICY_NAMES = {
    "history": {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"},
    "reliability": {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                    4: "best_available"},
    "durability": {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
                   4: "best_available"},
    "liveliness": {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
                   5: "best_available"},
}  # fmt: skip
"""rmw's policy numbers by name, as rclpy's QoS*Policy enums spell them (lower case)."""


def _policy(q: Any, kind: str) -> str:
    try:
        return _POLICY_NAMES[kind].get(int(getattr(q, kind)), "unknown")
    except (TypeError, ValueError):
        return "unknown"


def _duration(key: str, ns: int) -> str:
    return f"\n  {key}:\n    sec: {ns // 1_000_000_000}\n    nsec: {ns % 1_000_000_000}"


def offered_qos_yaml(profiles: Iterable[Any]) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML (metadata v9, policies by name) for rclpy QoS.

    ``profiles`` are rclpy QoS profiles (e.g. ``node.get_publishers_info_by_topic(topic)[i]
    .qos_profile``) or anything with their attributes: policies as rmw numbers or enums,
    durations with ``.nanoseconds``. No profiles gives ``[]``.
    """
    items = []
    for q in profiles:
        items.append(
            f"- history: {_policy(q, 'history')}"
            f"\n  depth: {q.depth}"
            f"\n  reliability: {_policy(q, 'reliability')}"
            f"\n  durability: {_policy(q, 'durability')}"
            + _duration("deadline", q.deadline.nanoseconds)
            + _duration("lifespan", q.lifespan.nanoseconds)
            + f"\n  liveliness: {_policy(q, 'liveliness')}"
            + _duration("liveliness_lease_duration", q.liveliness_lease_duration.nanoseconds)
            + f"\n  avoid_ros_namespace_conventions: "
            f"{str(q.avoid_ros_namespace_conventions).lower()}"
        )
    return "\n".join(items) if items else "[]"


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------


class BagWriter:
    """Writes serialized ROS 2 messages to one MCAP file, crash-safely (see the module doc).

    >>> with BagWriter("run.mcap") as bag:                      # doctest: +SKIP
    ...     bag.add_topic("/range", "sensor_msgs/msg/Range", offered_qos=pubs_qos)
    ...     bag.write("/range", cdr_bytes, log_time_ns)

    :meth:`write_message` serializes a message object and registers its topic on first use.
    Not thread-safe: call it from one thread (the node's executor).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        compression: str = "none",
        fsync: bool = False,
        overwrite: bool = True,
        clock: Callable[[], float] = time.monotonic,
        serialize: Callable[[Any], bytes] | None = None,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"compression {compression!r}: use one of {', '.join(COMPRESSIONS)}")
        if flush_period_s <= 0:
            raise BagError(f"flush_period_s {flush_period_s}: must be > 0")
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # (FileExistsError too: a part of the folder path is a file)
            raise BagError(
                f"{self.path}: cannot create its folder {self.path.parent} "
                f"({exc.strerror or exc}); choose another path"
            ) from None
        try:
            self._file: IO[bytes] = open(self.path, "wb" if overwrite else "xb")
        except FileExistsError:
            raise BagError(
                f"{self.path}: exists; choose another path or allow overwrite "
                "(recorder: -p overwrite:=true)"
            ) from None
        except OSError as exc:
            raise BagError(
                f"{self.path}: cannot create the MCAP file ({exc.strerror or exc}); "
                "choose a writable path"
            ) from None
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=COMPRESSIONS[compression]
        )
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._file.flush()
        except OSError as exc:
            # (close() flushes the same buffer again and raised a second, chained OSError:
            # a full disk was two tracebacks and exit 1, and left an empty file behind)
            with contextlib.suppress(OSError):
                self._file.close()
            with contextlib.suppress(OSError):
                if self.path.is_file():
                    self.path.unlink()
            raise BagError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.message_counts: dict[str, int] = {}
        self.bytes_written = 0
        """Message payload bytes written (CDR), not counting MCAP framing."""
        self.flush_period_s = flush_period_s
        self._fsync = fsync
        self._clock = clock
        self._serialize = serialize
        self.last_flush = clock()
        self.closed = False

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def topics(self) -> list[str]:
        return list(self._channels)

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def add_topic(
        self,
        topic: str,
        msg_type: type | str,
        *,
        offered_qos: Iterable[Any] | str = (),
        hash_string: str | None = None,
    ) -> int:
        """Register a channel (and its type's schema, once); return the channel id.

        ``offered_qos`` is the publishers' QoS profiles (or the YAML string already made);
        ``hash_string`` is the publisher's RIHS01 type hash, else the installed one is used.
        """
        if topic in self._channels:
            return self._channels[topic]
        name = type_name(msg_type)
        if name not in self._schemas:
            data = message_definition(name).encode("utf-8")
            self._schemas[name] = self._writer.register_schema(name, SCHEMA_ENCODING, data)
        qos = offered_qos if isinstance(offered_qos, str) else offered_qos_yaml(offered_qos)
        metadata = {"offered_qos_profiles": qos}
        hash_string = hash_string or type_hash(name)
        if hash_string:
            metadata["topic_type_hash"] = hash_string
        cid = self._writer.register_channel(topic, MESSAGE_ENCODING, self._schemas[name], metadata)
        self._channels[topic] = cid
        self.message_counts[topic] = 0
        return cid

    def write(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one CDR-serialized message on a registered topic; flush if one is due."""
        if self.closed:
            raise BagError(f"{self.path}: already closed")
        try:
            cid = self._channels[topic]
        except KeyError:
            raise BagError(f"{topic}: not registered; call add_topic first") from None
        t = int(log_time_ns)
        self._writer.add_message(
            cid, log_time=t, data=data, publish_time=t if publish_time_ns is None
            else int(publish_time_ns)
        )
        self.message_counts[topic] += 1
        self.bytes_written += len(data)
        self.maybe_flush()

    def write_message(self, topic: str, msg: Any, log_time_ns: int, **add_topic: Any) -> None:
        """Serialize a ROS message with the writer's ``serialize``, then :meth:`write`.

        ``serialize`` is rclpy's ``serialize_message`` (the bytes rclpy puts on the wire),
        handed in by the caller: this module stays free of rclpy.
        """
        if self._serialize is None:
            raise BagError(
                f"{self.path}: write_message needs BagWriter(serialize=...), e.g. "
                "rclpy.serialization.serialize_message; or pass CDR bytes to write()"
            )
        if topic not in self._channels:
            self.add_topic(topic, type(msg), **add_topic)
        self.write(topic, self._serialize(msg), log_time_ns)

    def maybe_flush(self) -> bool:
        """Flush when ``flush_period_s`` has passed since the last flush; return whether it did."""
        if self.closed or self._clock() - self.last_flush < self.flush_period_s:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (and the disk, with ``fsync``)."""
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self.last_flush = self._clock()

    def discard(self) -> None:
        """Delete the file: for a recording refused before it began (the recorder's start
        failed after the file was opened), so no empty file is left. A writer that holds
        messages, or whose path no longer names its file (replaced, a symlink), or that
        cannot delete it, closes it as :meth:`close` does instead."""
        if self.closed:
            return
        if not any(self.message_counts.values()):
            try:
                if os.path.samestat(os.fstat(self._file.fileno()), os.lstat(self.path)):
                    self.path.unlink()
                    self.closed = True
                    self._file.close()
                    return
            except OSError:
                pass
        self.close()

    def close(self) -> None:
        """Write the summary and footer and close the file; safe to call twice."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------

TORN_TAIL = (EndOfFile, CRCValidationError, struct.error, UnicodeDecodeError, ZstdError)
"""What mcap's stream reader raises on a file cut short: EOF, a short read, a torn chunk."""


@dataclass
class LostChunk:
    """A chunk that could not be read (bad CRC, undecodable): what the file says it held."""

    offset: int
    start_ns: int
    end_ns: int
    messages: int | None
    """From the chunk's message indexes; None when the file has none for it."""
    reason: str


@dataclass
class ReadReport:
    """What a read found: messages recovered (all topics), chunks lost, a missing summary.

    Filled in by :func:`read_records` / :func:`read_messages` as they go; final once the
    iteration has ended. :meth:`describe` is the one-line warning (None for an intact file).
    """

    path: Path
    recovered: int = 0
    """Messages read back, on every topic (also those not asked for)."""
    total: int | None = None
    """Messages the file holds according to its summary statistics; None without a summary."""
    has_summary: bool = True
    data_complete: bool = True
    """The data section was read to its end (DataEnd record); False for a cut file."""
    lost: list[LostChunk] = field(default_factory=list)
    first_ns: int | None = None
    """Log time the recording starts at (summary statistics, else the first chunk or message)."""
    last_ns: int | None = None
    """Latest log time recovered."""
    stopped_by: str | None = None
    """Why a front-to-back read stopped early (the exception's type name)."""

    @property
    def intact(self) -> bool:
        return self.has_summary and self.data_complete and not self.lost

    @property
    def lost_messages(self) -> int | None:
        """Messages in the lost chunks (None if a lost chunk's count is unknown)."""
        if self.total is not None:
            return self.total - self.recovered
        counts = [c.messages for c in self.lost]
        return None if None in counts else sum(counts)  # type: ignore[arg-type]

    def _t(self, ns: int) -> float:
        return (ns - (self.first_ns or 0)) * 1e-9

    def describe(self) -> str | None:
        """The damage in one line, naming lost intervals (log times) and counts; None if none."""
        if self.intact:
            return None
        parts = []
        if self.lost:
            spans = ", ".join(
                f"t = {self._t(c.start_ns):.2f}-{self._t(c.end_ns):.2f} s (log time "
                f"{c.start_ns * 1e-9:.3f}-{c.end_ns * 1e-9:.3f} s, "
                f"{'?' if c.messages is None else c.messages} messages)"
                for c in self.lost
            )
            reasons = ", ".join(sorted({c.reason for c in self.lost}))
            lost = self.lost_messages
            of = f" of {self.total}" if self.total is not None else ""
            parts.append(
                f"{len(self.lost)} corrupt chunk{'s' * (len(self.lost) > 1)} skipped ({reasons}):"
                f" lost {spans}; {self.recovered}{of} messages recovered"
                + (f", {lost} lost (all topics)" if lost is not None else " (all topics)")
            )
        if not self.data_complete:
            reached = 0.0 if self.last_ns is None else self._t(self.last_ns)
            parts.append(
                "file truncated (recorder killed, or still being written): last complete chunk "
                f"at t = {reached:.1f} s of the recording; {self.recovered} messages recovered, "
                "anything later is lost"
            )
        elif not self.has_summary and not self.lost:
            parts.append(f"summary missing, all {self.recovered} messages recovered")
        elif not self.has_summary:
            parts.append("summary missing")
        return "; ".join(parts)


def _chunk_error(exc: BaseException) -> str:
    if isinstance(exc, UnknownCompression):
        return str(exc)
    return "CRC mismatch" if isinstance(exc, CRCValidationError) else type(exc).__name__


def _chunk_records(chunk: Chunk) -> list[Any]:
    """The chunk's records, its CRC checked; a compression mcap cannot read is named."""
    if chunk.compression not in READABLE_COMPRESSIONS:
        raise UnknownCompression(f"unknown compression {chunk.compression!r}")
    return breakup_chunk(chunk, validate_crc=True)


def _read_summary(f: IO[bytes], size: int) -> Summary | None:
    """The summary through mcap's seeking reader, None when the file has no usable one.

    Trusted only when the file ends in the MCAP magic (a cut file ends mid-record, and its
    last bytes could happen to parse as a footer) and every chunk index points inside it.
    """
    if size < 2 * len(MCAP_MAGIC):
        return None
    f.seek(size - len(MCAP_MAGIC))
    if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return None
    try:
        f.seek(0)
        summary = SeekingReader(f).get_summary()
    except (McapError, *TORN_TAIL, OSError, ValueError):
        return None
    if summary is None or any(
        ci.chunk_start_offset + ci.chunk_length > size for ci in summary.chunk_indexes
    ):
        return None
    return summary


def _indexed_count(f: IO[bytes], ci: ChunkIndex) -> int | None:
    """How many messages a chunk held, from the message index records written after it."""
    if not ci.message_index_offsets:
        return None
    n = 0
    try:
        for offset in ci.message_index_offsets.values():
            f.seek(offset)
            rec = next(StreamReader(f, skip_magic=True).records)
            if not isinstance(rec, MessageIndex):
                return None
            n += len(rec.records)
    except Exception:  # a damaged index: the count is unknown, the chunk is lost anyway
        return None
    return n


def read_records(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    *,
    report: ReadReport | None = None,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Yield mcap's ``(schema, channel, message)`` in file order, skipping what is damaged.

    A file with a summary is read chunk by chunk through its chunk indexes, so a chunk that
    fails its CRC (or cannot be decompressed) is skipped and every later chunk still read;
    the lost chunk's log-time span and message count (from its message indexes) go into
    ``report``. A file without one (recorder killed, footer cut off) is read front to back
    up to its last complete chunk, also skipping a bad chunk whose framing is intact.
    ``report.recovered`` counts every message read, asked-for topic or not.
    """
    rep = report if report is not None else ReadReport(Path(path))
    rep.path = Path(path)
    wanted = None if topics is None else set(topics)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        summary = _read_summary(f, size)
        if summary is not None and summary.chunk_indexes:
            yield from _read_indexed(f, summary, wanted, rep)
        else:
            rep.has_summary = summary is not None
            f.seek(0)
            yield from _read_linear(f, wanted, rep)


def _take(
    rep: ReadReport, records: Iterable[Any], schemas: dict, channels: dict, wanted: set | None
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    for rec in records:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            channel = channels.get(rec.channel_id)
            if channel is None:
                raise McapError(f"message on channel {rec.channel_id}, which has no record")
            rep.recovered += 1
            rep.last_ns = rec.log_time if rep.last_ns is None else max(rep.last_ns, rec.log_time)
            if rep.first_ns is None:
                rep.first_ns = rec.log_time
            if wanted is None or channel.topic in wanted:
                yield schemas.get(channel.schema_id), channel, rec


def _read_indexed(
    f: IO[bytes], summary: Summary, wanted: set | None, rep: ReadReport
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    schemas, channels = dict(summary.schemas), dict(summary.channels)
    stats = summary.statistics
    if stats is not None:
        rep.total = stats.message_count
        rep.first_ns = stats.message_start_time
    else:
        rep.first_ns = min(ci.message_start_time for ci in summary.chunk_indexes)
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        try:
            f.seek(ci.chunk_start_offset)
            chunk = next(
                StreamReader(f, skip_magic=True, emit_chunks=True,
                             record_size_limit=ci.chunk_length).records
            )  # fmt: skip
            if not isinstance(chunk, Chunk):
                raise McapError(f"{type(chunk).__name__} where the index has a chunk")
            records = _chunk_records(chunk)
        except Exception as exc:  # any failure to read a chunk loses that chunk, not the file
            rep.lost.append(LostChunk(ci.chunk_start_offset, ci.message_start_time,
                                      ci.message_end_time, _indexed_count(f, ci),
                                      _chunk_error(exc)))  # fmt: skip
            continue
        yield from _take(rep, records, schemas, channels, wanted)


def _read_linear(
    f: IO[bytes], wanted: set | None, rep: ReadReport
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    rep.data_complete = False
    last_lost: LostChunk | None = None
    last_was_lost = False
    it = StreamReader(f, emit_chunks=True).records
    while True:
        offset = f.tell()
        try:
            rec = next(it)
        except StopIteration:
            break
        except (McapError, *TORN_TAIL) as exc:
            rep.stopped_by = type(exc).__name__
            break
        if isinstance(rec, Chunk):
            if rep.first_ns is None:
                rep.first_ns = rec.message_start_time
            try:
                records = _chunk_records(rec)
            except Exception as exc:  # lost chunk; see read_records
                last_lost = LostChunk(offset, rec.message_start_time, rec.message_end_time, 0,
                                      _chunk_error(exc))  # fmt: skip
                rep.lost.append(last_lost)
                last_was_lost = True
                continue
            last_was_lost = False
            yield from _take(rep, records, schemas, channels, wanted)
        elif isinstance(rec, MessageIndex):
            if last_was_lost and last_lost is not None and last_lost.messages is not None:
                last_lost.messages += len(rec.records)
        else:
            last_was_lost = False
            if isinstance(rec, DataEnd):
                rep.data_complete = True
            elif isinstance(rec, Statistics):
                rep.total = rec.message_count
            else:
                yield from _take(rep, [rec], schemas, channels, wanted)
    if not rep.data_complete and rep.lost and rep.lost[-1] is last_lost and last_was_lost:
        rep.lost.pop()  # the torn last chunk of a cut file: truncation, not corruption
    for chunk in rep.lost:  # no message index followed it: its count is unknown, not 0
        if chunk.messages == 0:
            chunk.messages = None


def read_decoded(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    *,
    report: ReadReport | None = None,
) -> Iterator[tuple[Channel, Message, Any]]:
    """Yield mcap's ``(channel, message, decoded message)`` in file order: for a reader
    that needs the channel (its id, to tell two recordings merged into one file) beside
    the decoded message. The rules are :func:`read_messages`'s."""
    rep = report if report is not None else ReadReport(Path(path))
    factory = DecoderFactory()
    decoders: dict[int, Callable[[bytes], Any]] = {}
    for schema, channel, message in read_records(path, topics, report=rep):
        decode = decoders.get(channel.id)
        if decode is None:
            decode = factory.decoder_for(channel.message_encoding, schema)
            if decode is None:
                raise BagError(f"{path}: {channel.topic} {_undecodable(channel, schema)}")
            decoders[channel.id] = decode
        yield channel, message, decode(message.data)


def _undecodable(channel: Channel, schema: Schema | None) -> str:
    """Why mcap-ros2-support cannot decode a channel, in words (its decoder only says None)."""
    if channel.message_encoding != MESSAGE_ENCODING:
        return f"is {channel.message_encoding or 'of no'} encoding, not ROS 2 CDR"
    if schema is None:
        return "has no schema (schema id 0), so its CDR cannot be decoded"
    if schema.encoding != SCHEMA_ENCODING:
        return (f"is CDR with a {schema.encoding or 'blank'} schema; only {SCHEMA_ENCODING} "
                "schemas (.msg text, as our recorder and ros2 bag record by default write) "
                "can be decoded here")  # fmt: skip
    return "is not ROS 2 CDR with a ros2msg schema"


def read_messages(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    *,
    allow_truncated: bool = True,
    report: ReadReport | None = None,
) -> Iterator[BagMessage]:
    """Yield ``(topic, message, log_time_ns)`` in file (= receive) order.

    Messages are decoded by mcap-ros2-support from the file's own schemas (attribute access
    like the ROS message: ``m.message.header.stamp.sec``), so no ROS install is needed.
    Damage is skipped as :func:`read_records` says and described in ``report``; with
    ``allow_truncated=False`` a file that is not intact raises :class:`BagError` (after its
    readable messages) with that description. A message that cannot be decoded raises
    mcap-ros2-support's error: that is a bad file, not a short one.
    """
    rep = report if report is not None else ReadReport(Path(path))
    for channel, message, decoded in read_decoded(path, topics, report=rep):
        yield BagMessage(channel.topic, decoded, message.log_time)
    if not allow_truncated and not rep.intact:
        what = "ends before its footer" if not rep.data_complete else "is damaged"
        raise BagError(f"{path}: {what}: {rep.describe()}")
