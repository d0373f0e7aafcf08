"""Benewake TFmini S UART protocol: a byte-stream parser and the configuration commands.

No ROS import here: the ``lidar`` node, tests and any replay tool share this parser.

Data frame (9 bytes, 115200 8N1, 100 Hz by default)::

    59 59 DistL DistH StrL StrH TempL TempH CS     CS = (sum of bytes 0-7) & 0xFF

Distance is a little-endian int16 in cm (negative values are error codes), strength an
unsigned 16-bit amplitude, temperature ``raw / 8 - 256`` degrees C.

Command and response frames: ``5A Len ID Payload CS``, ``Len`` counting every byte from
the header to the checksum, multi-byte payloads little endian, the same checksum rule.

Validity rules, applied in this order (datasheet, SJ-PM-TFmini-S):

=================================  ===================  ==========================
condition                          :class:`Validity`     REP-117 range
=================================  ===================  ==========================
distance == -1 or strength < 100   ``WEAK_SIGNAL``      +inf (no return)
distance == -2 or strength == max  ``SATURATED``        NaN (erroneous)
distance == -4                     ``AMBIENT_LIGHT``    NaN (erroneous)
any other negative distance        ``ERROR_CODE``       NaN (erroneous)
distance < 0.1 m                   ``TOO_CLOSE``        -inf
distance > 12 m                    ``TOO_FAR``          +inf
=================================  ===================  ==========================

Example::

    parser = TFminiParser()
    for item in parser.feed(serial_port.read(64)):
        if isinstance(item, Reading) and item.valid:
            use(item.distance_m)
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

FRAME_HEADER = b"\x59\x59"
FRAME_LEN = 9
COMMAND_HEADER = 0x5A

MIN_RANGE_M = 0.1
MAX_RANGE_M = 12.0
MIN_STRENGTH = 100
SATURATED_STRENGTH = 0xFFFF
FIELD_OF_VIEW_RAD = math.radians(2.0)
"""Datasheet: 2 degrees full angle."""
MAX_FRAME_RATE_HZ = 1000


def checksum(data: bytes) -> int:
    """Low byte of the sum of ``data``: the rule for data frames and command frames alike."""
    return sum(data) & 0xFF


class Validity(enum.Enum):
    """Why a reading is (in)valid; ``rep117`` is the ``sensor_msgs/Range.range`` to report."""

    OK = ("ok", None)
    WEAK_SIGNAL = ("weak signal (no return)", math.inf)
    SATURATED = ("signal saturated", math.nan)
    AMBIENT_LIGHT = ("ambient light saturated", math.nan)
    ERROR_CODE = ("sensor error code", math.nan)
    TOO_CLOSE = ("closer than 0.1 m", -math.inf)
    TOO_FAR = ("farther than 12 m", math.inf)

    def __init__(self, text: str, rep117: float | None) -> None:
        self.text = text
        self.rep117 = rep117


_ERROR_CODES: dict[int, Validity] = {
    -1: Validity.WEAK_SIGNAL,
    -2: Validity.SATURATED,
    -4: Validity.AMBIENT_LIGHT,
}


@dataclass(frozen=True)
class Reading:
    """One checksum-valid data frame, valid or not: invalid readings are reported, not dropped."""

    distance_cm: int
    """Signed raw distance; negative values are the sensor's error codes."""
    strength: int
    temperature_c: float
    validity: Validity

    @property
    def valid(self) -> bool:
        return self.validity is Validity.OK

    @property
    def distance_m(self) -> float:
        return self.distance_cm / 100.0

    @property
    def range_m(self) -> float:
        """The value for ``Range.range``: the distance if valid, else REP-117's inf/NaN code."""
        rep = self.validity.rep117
        return self.distance_m if rep is None else rep


def classify(distance_cm: int, strength: int) -> Validity:
    """Apply the datasheet's validity rules (module docstring table) to one frame."""
    if distance_cm < 0:
        return _ERROR_CODES.get(distance_cm, Validity.ERROR_CODE)
    if strength == SATURATED_STRENGTH:
        return Validity.SATURATED
    if strength < MIN_STRENGTH:
        return Validity.WEAK_SIGNAL
    if distance_cm < MIN_RANGE_M * 100:
        return Validity.TOO_CLOSE
    if distance_cm > MAX_RANGE_M * 100:
        return Validity.TOO_FAR
    return Validity.OK


def decode_frame(frame: bytes) -> Reading:
    """Decode a 9-byte frame whose header and checksum have already been checked."""
    dist, strength, temp_raw = struct.unpack_from("<hHH", frame, 2)
    return Reading(dist, strength, temp_raw / 8.0 - 256.0, classify(dist, strength))


# --- configuration commands -------------------------------------------------------------


class Command(enum.IntEnum):
    """Command identifiers (byte 2) of the TFmini S configuration protocol."""

    FIRMWARE_VERSION = 0x01
    SYSTEM_RESET = 0x02
    FRAME_RATE = 0x03
    TRIGGER = 0x04
    OUTPUT_FORMAT = 0x05
    BAUD_RATE = 0x06
    OUTPUT_ENABLE = 0x07
    RESTORE_FACTORY = 0x10
    SAVE_SETTINGS = 0x11


def build_command(command: Command, payload: bytes = b"") -> bytes:
    """``5A Len ID Payload CS`` for any command."""
    body = bytes([COMMAND_HEADER, 4 + len(payload), command]) + payload
    return body + bytes([checksum(body)])


def set_frame_rate(hz: int) -> bytes:
    """Frame-rate command; 0 puts the sensor in triggered mode (the node never sends 0)."""
    if not 0 <= hz <= MAX_FRAME_RATE_HZ:
        raise ValueError(f"frame rate {hz} Hz outside 0-{MAX_FRAME_RATE_HZ}")
    return build_command(Command.FRAME_RATE, struct.pack("<H", hz))


def save_settings() -> bytes:
    """Write the current settings to the sensor's flash (``5A 04 11 6F``)."""
    return build_command(Command.SAVE_SETTINGS)


def frame_rate_is_exact(hz: int) -> bool:
    """The sensor runs at 1000/n Hz (datasheet); other rates are rounded by the sensor."""
    return hz > 0 and MAX_FRAME_RATE_HZ % hz == 0


@dataclass(frozen=True)
class Response:
    """A command response from the sensor: its command, payload and, where it has one, status."""

    command: Command
    payload: bytes

    @property
    def ok(self) -> bool | None:
        """Status responses (reset, restore, save): True on success; None for echoes."""
        if self.command in _STATUS_RESPONSES:
            return self.payload == b"\x00"
        return None

    @property
    def value(self) -> int:
        """The payload as a little-endian unsigned integer (frame rate, baud rate, ...)."""
        return int.from_bytes(self.payload, "little")


_STATUS_RESPONSES = frozenset(
    {Command.SYSTEM_RESET, Command.RESTORE_FACTORY, Command.SAVE_SETTINGS}
)
_RESPONSE_LENGTHS: dict[int, int] = {
    Command.FIRMWARE_VERSION: 7,
    Command.SYSTEM_RESET: 5,
    Command.FRAME_RATE: 6,
    Command.OUTPUT_FORMAT: 5,
    Command.BAUD_RATE: 8,
    Command.OUTPUT_ENABLE: 5,
    Command.RESTORE_FACTORY: 5,
    Command.SAVE_SETTINGS: 5,
}
"""Total response length by command id: a ``5A`` not followed by one of these is not a response."""


def _response_checksum_ok(frame: bytes) -> bool:
    """The checksum rule; status responses also accept the manual's listed value (sum - 1).

    The TFmini S manual prints e.g. ``5A 05 11 00 6F`` for a successful save, one less than
    the rule gives; firmware may follow either, and a response is only logged, never acted on.
    """
    want = checksum(frame[:-1])
    if frame[-1] == want:
        return True
    return frame[2] in _STATUS_RESPONSES and frame[-1] == (want - 1) & 0xFF


# --- the stream parser ------------------------------------------------------------------


class TFminiParser:
    """Turns an arbitrary byte stream into readings and command responses.

    Resynchronisation: at every position the buffer either starts a complete, checksum-valid
    data frame (``59 59``) or command response (``5A`` with a known id and length), or one byte
    is discarded and the search goes on. A candidate that fails its checksum costs one byte, not
    the whole frame, so a real header right behind a false one is still found. Incomplete
    candidates wait for the next :meth:`feed`. The buffer never holds more than one frame.

    Counters (monotonic, never reset): ``frames`` (checksum-valid data frames), ``invalid``
    (those whose reading is not valid), ``checksum_errors`` (``59 59`` candidates with a bad
    checksum, counted once per run of ``59`` bytes, so a stray ``59`` before a good header is not
    an error; a fragment or corrupt frame with ``59 59`` in its payload can count twice),
    ``responses``, ``bytes_discarded`` (every byte not part of a frame or response); and
    ``last_invalid``, the :class:`Validity` of the latest invalid reading.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0
        self.invalid = 0
        self.checksum_errors = 0
        self.responses = 0
        self.bytes_discarded = 0
        self.last_invalid: Validity | None = None
        """Why the latest invalid reading was invalid (for diagnostics)."""

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect); the counters keep counting."""
        self._buf.clear()

    def feed(self, data: bytes) -> list[Reading | Response]:
        """Append ``data`` and return every reading and response completed by it, in order."""
        buf = self._buf
        buf += data
        out: list[Reading | Response] = []
        i = 0
        while i < len(buf):
            head = buf[i]
            if head == FRAME_HEADER[0]:
                if i + 1 >= len(buf):
                    break  # a lone 59 at the end may start a header
                if buf[i + 1] == FRAME_HEADER[1]:
                    if i + FRAME_LEN > len(buf):
                        break
                    frame = bytes(buf[i : i + FRAME_LEN])
                    if checksum(frame[:-1]) == frame[-1]:
                        reading = decode_frame(frame)
                        self.frames += 1
                        if not reading.valid:
                            self.invalid += 1
                            self.last_invalid = reading.validity
                        out.append(reading)
                        i += FRAME_LEN
                        continue
                    # A 59 59 59 run: the candidate one byte on is the one that counts.
                    self.checksum_errors += buf[i + 2] != FRAME_HEADER[1]
            elif head == COMMAND_HEADER:
                if i + 3 > len(buf):
                    break
                length = _RESPONSE_LENGTHS.get(buf[i + 2])
                if length == buf[i + 1]:
                    if i + length > len(buf):
                        break
                    frame = bytes(buf[i : i + length])
                    if _response_checksum_ok(frame):
                        self.responses += 1
                        out.append(Response(Command(frame[2]), frame[3:-1]))
                        i += length
                        continue
            self.bytes_discarded += 1
            i += 1
        del buf[:i]
        return out
