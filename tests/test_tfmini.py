"""TFmini S protocol: resynchronisation, checksum, validity rules and command bytes, no ROS."""

from __future__ import annotations

import math
import struct

import pytest

from blimp_snn_core.drivers.tfmini import (
    Command,
    Reading,
    Response,
    TFminiParser,
    Validity,
    build_command,
    frame_rate_is_exact,
    save_settings,
    set_frame_rate,
)

# 123 cm, strength 500, temperature raw 2256 (26.0 C). Checksum by hand:
# 0x59+0x59+0x7B+0x00+0xF4+0x01+0xD0+0x08 = 0x2FA -> low byte 0xFA.
GOOD = bytes.fromhex("59 59 7B 00 F4 01 D0 08 FA")


def frame(dist_cm: int, strength: int = 500, temp_raw: int = 2256) -> bytes:
    """A data frame as the sensor sends it; cross-checked against GOOD below."""
    body = b"\x59\x59" + struct.pack("<hHH", dist_cm, strength, temp_raw)
    return body + bytes([sum(body) & 0xFF])


def readings(items: list[Reading | Response]) -> list[Reading]:
    return [r for r in items if isinstance(r, Reading)]


def test_frame_helper_matches_hand_computed_bytes():
    assert frame(123, 500, 2256) == GOOD


def test_valid_frame_decodes_distance_strength_temperature():
    p = TFminiParser()
    [r] = p.feed(GOOD)
    assert r == Reading(123, 500, 26.0, Validity.OK)
    assert r.valid and r.distance_m == pytest.approx(1.23) and r.range_m == pytest.approx(1.23)
    assert (p.frames, p.invalid, p.checksum_errors, p.bytes_discarded) == (1, 0, 0, 0)


@pytest.mark.parametrize(
    ("raw", "celsius"), [(2048, 0.0), (2256, 26.0), (2052, 0.5), (1848, -25.0), (0, -256.0)]
)
def test_temperature_is_raw_over_8_minus_256(raw, celsius):
    [r] = TFminiParser().feed(frame(100, 500, raw))
    assert r.temperature_c == celsius


def test_garbage_between_frames_is_discarded_and_counted():
    p = TFminiParser()
    junk1, junk2 = b"\x00\xff\x59\x12", b"\x5a\x5a\x01\x59"
    out = readings(p.feed(junk1 + GOOD + junk2 + frame(456) + b"\x33"))
    assert [r.distance_cm for r in out] == [123, 456]
    # every junk byte is dropped; the trailing 0x33 too (it cannot start a frame)
    assert p.bytes_discarded == len(junk1) + len(junk2) + 1
    assert p.checksum_errors == 0 and p.frames == 2


def test_stray_59_right_before_a_header_is_not_a_checksum_error():
    p = TFminiParser()
    assert readings(p.feed(b"\x59" + GOOD))[0].distance_cm == 123
    assert (p.checksum_errors, p.bytes_discarded) == (0, 1)


def test_header_split_across_feeds():
    p = TFminiParser()
    assert p.feed(b"\x01" + GOOD[:1]) == []
    assert p.feed(GOOD[1:2]) == []
    assert p.feed(GOOD[2:7]) == []
    [r] = p.feed(GOOD[7:])
    assert r.distance_cm == 123 and p.bytes_discarded == 1


def test_byte_by_byte_stream_yields_every_frame():
    p, out = TFminiParser(), []
    for b in (GOOD + frame(200) + frame(300)) * 3:
        out += readings(p.feed(bytes([b])))
    assert [r.distance_cm for r in out] == [123, 200, 300] * 3
    assert p.bytes_discarded == 0


def test_false_header_inside_a_payload_is_skipped():
    # strength 0x5959 puts "59 59" in the payload; joining the stream mid-frame, right at that
    # false header, the parser must drop it and lock on to the next real frame
    with_false_header = frame(123, 0x5959)
    assert with_false_header[4:6] == b"\x59\x59"
    p = TFminiParser()
    out = readings(p.feed(with_false_header[4:] + GOOD))
    assert [r.distance_cm for r in out] == [123]
    assert out[0].strength == 500
    assert p.checksum_errors == 1 and p.bytes_discarded == 5
    # read whole, the same frame is a valid reading with strength 22873
    [r] = TFminiParser().feed(with_false_header)
    assert r.strength == 0x5959 and r.valid


def test_corrupt_checksum_is_counted_and_never_returned():
    bad = GOOD[:-1] + bytes([GOOD[-1] ^ 0x01])
    p = TFminiParser()
    out = readings(p.feed(bad + frame(200)))
    assert [r.distance_cm for r in out] == [200]
    assert p.checksum_errors == 1 and p.frames == 1 and p.bytes_discarded == len(bad)


def test_corrupt_payload_byte_is_a_checksum_error():
    bad = bytearray(GOOD)
    bad[2] ^= 0x40  # distance 123 -> 59 cm would be plausible; the checksum catches it
    p = TFminiParser()
    assert readings(p.feed(bytes(bad) + GOOD)) == [Reading(123, 500, 26.0, Validity.OK)]
    assert p.checksum_errors == 1


def test_truncated_frame_followed_by_a_good_one():
    p = TFminiParser()
    out = readings(p.feed(GOOD[:5] + frame(321)))
    assert [r.distance_cm for r in out] == [321]
    assert p.checksum_errors == 1 and p.bytes_discarded == 5 and p.frames == 1


@pytest.mark.parametrize(
    ("dist", "strength", "validity", "rep117"),
    [
        (123, 99, Validity.WEAK_SIGNAL, math.inf),
        (123, 100, Validity.OK, 1.23),
        (123, 65535, Validity.SATURATED, math.nan),
        (123, 65534, Validity.OK, 1.23),
        (-1, 500, Validity.WEAK_SIGNAL, math.inf),
        (-2, 500, Validity.SATURATED, math.nan),
        (-4, 500, Validity.AMBIENT_LIGHT, math.nan),
        (-3, 500, Validity.ERROR_CODE, math.nan),
        (-1, 20, Validity.WEAK_SIGNAL, math.inf),  # error code wins over strength
        (5, 500, Validity.TOO_CLOSE, -math.inf),
        (9, 500, Validity.TOO_CLOSE, -math.inf),
        (10, 500, Validity.OK, 0.10),
        (1200, 500, Validity.OK, 12.0),
        (1201, 500, Validity.TOO_FAR, math.inf),
        (1300, 500, Validity.TOO_FAR, math.inf),
    ],
)
def test_validity_rules_and_rep117_range(dist, strength, validity, rep117):
    p = TFminiParser()
    [r] = p.feed(frame(dist, strength))
    assert r.distance_cm == dist and r.strength == strength
    assert r.validity is validity
    assert r.valid is (validity is Validity.OK)
    assert p.invalid == (0 if r.valid else 1) and p.frames == 1
    assert p.last_invalid is (None if r.valid else validity)
    if math.isnan(rep117):
        assert math.isnan(r.range_m)
    else:
        assert r.range_m == pytest.approx(rep117)


def test_error_code_bytes_are_negative_int16():
    # -1 as little-endian int16 is FF FF: the frame the sensor sends with no return
    [r] = TFminiParser().feed(bytes.fromhex("59 59 FF FF 00 00 00 09 B9"))
    assert r.distance_cm == -1 and r.validity is Validity.WEAK_SIGNAL
    assert r.temperature_c == pytest.approx(32.0)


def test_invalid_readings_are_not_valid_ranges():
    for f in (frame(5), frame(1300), frame(-1), frame(-2), frame(-4), frame(100, 50)):
        [r] = TFminiParser().feed(f)
        assert not r.valid
        assert not (0.1 <= r.range_m <= 12.0)


def test_save_settings_command_bytes():
    assert save_settings() == bytes.fromhex("5A 04 11 6F")


def test_set_frame_rate_command_bytes():
    # 0x5A + 0x06 + 0x03 + 0x64 + 0x00 = 0xC7
    assert set_frame_rate(100) == bytes.fromhex("5A 06 03 64 00 C7")
    # the manual's own example: 1000 Hz = 0x03E8, little endian
    assert set_frame_rate(1000) == bytes.fromhex("5A 06 03 E8 03 4E")
    with pytest.raises(ValueError, match="1001"):
        set_frame_rate(1001)


@pytest.mark.parametrize(
    ("command", "payload", "expected"),
    [
        (Command.FIRMWARE_VERSION, b"", "5A 04 01 5F"),
        (Command.SYSTEM_RESET, b"", "5A 04 02 60"),
        (Command.TRIGGER, b"", "5A 04 04 62"),
        (Command.OUTPUT_FORMAT, b"\x01", "5A 05 05 01 65"),
        (Command.OUTPUT_ENABLE, b"\x00", "5A 05 07 00 66"),
        (Command.RESTORE_FACTORY, b"", "5A 04 10 6E"),
    ],
)
def test_command_table_matches_manual(command, payload, expected):
    assert build_command(command, payload) == bytes.fromhex(expected)


def test_frame_rate_exactness():
    exact = [hz for hz in (0, 1, 10, 30, 100, 250, 333, 1000) if frame_rate_is_exact(hz)]
    assert exact == [1, 10, 100, 250, 1000]


def test_command_responses_interleaved_with_frames():
    p = TFminiParser()
    echo = set_frame_rate(250)  # the sensor echoes the frame-rate command
    saved = bytes.fromhex("5A 05 11 00 70")  # status 0 with the rule's checksum
    saved_manual = bytes.fromhex("5A 05 11 00 6F")  # as printed in the manual
    failed = bytes.fromhex("5A 05 11 01 71")
    version = bytes.fromhex("5A 07 01 03 02 01") + bytes([(0x5A + 7 + 1 + 3 + 2 + 1) & 0xFF])
    out = p.feed(GOOD + echo + GOOD + saved + saved_manual + failed + version + GOOD)
    kinds = "".join("R" if isinstance(x, Reading) else "C" for x in out)
    assert kinds == "RCRCCCCR"
    rate, ok1, ok2, bad, ver = (x for x in out if isinstance(x, Response))
    assert rate.command is Command.FRAME_RATE and rate.value == 250 and rate.ok is None
    assert ok1.ok is True and ok2.ok is True and bad.ok is False
    assert ver.command is Command.FIRMWARE_VERSION and ver.payload == b"\x03\x02\x01"
    assert p.responses == 5 and p.bytes_discarded == 0 and p.frames == 3


def test_a_5a_in_the_stream_that_is_no_response_costs_one_byte():
    p = TFminiParser()
    # 5A with an unknown id, then 5A with a known id but a bad checksum
    out = p.feed(b"\x5a\x05\x99" + GOOD + bytes.fromhex("5A 06 03 64 00 00") + GOOD)
    assert len(readings(out)) == 2 and p.responses == 0
    assert p.bytes_discarded == 3 + 6


def test_reset_drops_a_partial_frame_but_keeps_counters():
    p = TFminiParser()
    p.feed(GOOD + GOOD[:4])
    p.reset()
    assert p.feed(GOOD[4:]) == []  # the tail alone is no frame
    assert readings(p.feed(GOOD))[0].distance_cm == 123
    assert p.frames == 2
