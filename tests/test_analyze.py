"""``blimp-snn analyze``: figures of recorded runs, grouping, plots, damage and foreign files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")  # the synthetic files are written with rclpy's serializer

from flight_files import pid_flight, step_response, write_flight

from blimp_snn_core.records.flights import load_flight
from blimp_snn_ros.cli import main


def analyze(capsys, *argv: object) -> tuple[int, str, str]:
    rc = main(["analyze", *map(str, argv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def step_figures(report: dict, run: int = 0) -> dict:
    return next(s for s in report["runs"][run]["steps"] if s["direction"] == "up")


def test_figures_of_a_synthetic_run_are_the_known_ones(tmp_path, capsys):
    path = write_flight(tmp_path / "known.mcap", step_response(overshoot=0.2, offset=0.03))
    rc, out, _ = analyze(capsys, path, "--json", tmp_path / "r.json", "--plot", tmp_path / "p.png")
    assert rc == 0
    up = step_figures(json.loads((tmp_path / "r.json").read_text()))
    assert up["start_m"] == pytest.approx(0.5) and up["target_m"] == pytest.approx(1.0)
    assert up["rise_time_s"] == pytest.approx(0.8, abs=0.11)
    assert up["overshoot_m"] == pytest.approx(0.2, abs=0.006)
    assert up["ss_error_m"] == pytest.approx(0.03, abs=1e-6)
    assert up["ss_bias_m"] == pytest.approx(0.03, abs=1e-6)
    assert up["oscillation_m"] == pytest.approx(0.0, abs=1e-9)
    assert up["effort_v"] == pytest.approx(1.0)
    assert up["settling_time_s"] == pytest.approx(2.75, abs=0.1)  # 1.2 -> 1.05 m at +2.70 s
    assert "sim/altitude (true altitude)" in out and "20.0 (40%)" in out and "ss|e| cm" in out
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def test_lidar_is_used_and_named_when_the_true_altitude_is_absent(tmp_path, capsys):
    path = write_flight(tmp_path / "real.mcap", step_response(overshoot=0.1), true_altitude=False)
    rc, out, _ = analyze(capsys, path, "--json", tmp_path / "r.json")
    report = json.loads((tmp_path / "r.json").read_text())
    assert rc == 0 and "altitude from range (lidar)" in out
    assert step_figures(report)["overshoot_m"] == pytest.approx(0.1, abs=0.006)


@pytest.mark.parametrize("slash", [True, False])
def test_rosbag2_file_reads_like_ours(tmp_path, capsys, slash):
    """ros2 bag record: wall-clock log times, /clock, QoS metadata, leading slashes or not."""
    ours = write_flight(tmp_path / "ours.mcap", step_response())
    bag2 = write_flight(tmp_path / "bag2_0.mcap", step_response(), rosbag2=True, slash=slash)
    rc, out, _ = analyze(capsys, ours, bag2, "--json", tmp_path / "r.json")
    report = json.loads((tmp_path / "r.json").read_text())
    assert rc == 0 and "sim time from the recorded /clock" in out
    a, b = step_figures(report, 0), step_figures(report, 1)
    for key in ("rise_time_s", "overshoot_m", "ss_error_m", "settling_time_s"):
        assert b[key] == pytest.approx(a[key], abs=0.011), key


def test_three_runs_give_mean_and_spread_per_controller(tmp_path, capsys):
    paths = []
    for k, over in enumerate((0.1, 0.2, 0.3)):
        spec = step_response(overshoot=over)
        spec.mode = "pid"
        paths.append(write_flight(tmp_path / f"run{k}.mcap", spec))
    pd = pid_flight(1, mode=None)
    pd.terms.pop("i")  # p + d only: the mode is read from the terms recorded
    paths.append(write_flight(tmp_path / "flight.mcap", pd))
    rc, out, _ = analyze(capsys, *paths, "--json", tmp_path / "r.json",
                         "--plot", tmp_path / "p.png")
    assert rc == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert set(report["controllers"]) == {"pid", "pd"}
    over = report["controllers"]["pid"]["stats"]["up"]["overshoot_m"]
    assert over["mean"] == pytest.approx(0.2, abs=0.006) and over["n"] == 3
    assert over["sd"] == pytest.approx(0.1, abs=0.006)
    assert over["min"] == pytest.approx(0.1, abs=0.006)
    sources = [r["controller_source"] for r in report["runs"]]
    assert sources == ["/diagnostics mode"] * 3 + ["controller/<term> topics"]
    assert "controller pid: 3 runs" in out and "mean +- sd" in out
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_controller_from_the_file_name_when_nothing_else_says(tmp_path, capsys):
    spec = step_response()
    path = write_flight(tmp_path / "sim_snn_full.mcap", spec)
    assert load_flight(path).controller == "snn_full"
    assert load_flight(write_flight(tmp_path / "x.mcap", spec)).controller == "unknown"


def test_truncated_file_is_analysed_up_to_its_last_chunk(tmp_path, capsys):
    full = write_flight(tmp_path / "full.mcap", step_response(duration=40.0), flush_every=500)
    data = full.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    rc, out, _ = analyze(capsys, cut, "--json", tmp_path / "r.json")
    assert rc == 0
    assert "WARNING: file truncated" in out and "messages recovered" in out
    run = json.loads((tmp_path / "r.json").read_text())["runs"][0]
    assert 20.0 < run["duration_s"] < 39.0
    assert "last complete chunk at t = " in run["damage"]
    n = int(run["damage"].split(";")[1].split()[0])
    assert 0 < n < load_flight(full).messages


def _chunks(path: Path) -> list:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)  # fmt: skip


def test_corrupt_chunk_mid_file_is_skipped_and_the_rest_analysed(tmp_path, capsys):
    full = write_flight(tmp_path / "full.mcap", step_response(duration=40.0), flush_every=500)
    total = load_flight(full).messages
    chunks = _chunks(full)
    bad = chunks[len(chunks) // 2]
    data = bytearray(full.read_bytes())
    data[bad.chunk_start_offset + bad.chunk_length - 20] ^= 0xFF
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(data))
    rc, out, _ = analyze(capsys, corrupt, "--json", tmp_path / "r.json")
    assert rc == 0
    run = json.loads((tmp_path / "r.json").read_text())["runs"][0]
    assert run["duration_s"] > 39.0  # read on past the bad chunk, to the end
    t0, t1 = bad.message_start_time * 1e-9, bad.message_end_time * 1e-9
    assert f"t = {t0:.2f}-{t1:.2f} s" in run["damage"]
    assert f"{total - 500} of {total} messages recovered, 500 lost (all topics)" in run["damage"]
    assert run["messages"] == total - 500 and "truncated" not in out
    assert "WARNING: 1 corrupt chunk skipped (CRC mismatch)" in out
    assert "missed ticks" not in out  # (the lost chunk's ticks were answered: not a stall)


def test_missing_summary_with_every_message_says_all_recovered(tmp_path, capsys):
    from mcap.records import DataEnd
    from mcap.stream_reader import StreamReader

    full = write_flight(tmp_path / "full.mcap", step_response(duration=20.0), flush_every=500)
    with open(full, "rb") as f:
        end = next(f.tell() for rec in StreamReader(f, emit_chunks=True).records
                   if isinstance(rec, DataEnd))  # fmt: skip
    cut = tmp_path / "no_summary.mcap"
    cut.write_bytes(full.read_bytes()[:end])
    total = load_flight(full).messages
    rc, out, _ = analyze(capsys, cut, "--json", tmp_path / "r.json")
    assert rc == 0
    assert f"WARNING: summary missing, all {total} messages recovered" in out
    assert "later is lost" not in out and "truncated" not in out


def _write_foreign_profile(path: Path) -> Path:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="test")
        sid = w.register_schema("std_msgs/Float64", "ros1msg", b"float64 data")
        cid = w.register_channel("/altitude_setpoint", "ros1", sid)
        w.add_message(cid, log_time=0, data=b"\0" * 8, publish_time=0)
        w.finish()
    return path


@pytest.mark.parametrize(
    "make, expect",
    [
        (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64) or p, "(a PNG image)"),
        (lambda p: p.write_text("time,altitude\n0,0.5\n") or p, "not an MCAP file"),
        (lambda p: p.write_bytes(b"") or p, "not an MCAP file (empty)"),
        (lambda p: p.write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 40) or p, "MCAP header unreadable"),
        (_write_foreign_profile, "profile 'ros1'"),
        (lambda p: p, "no such file"),
    ],
)
def test_foreign_or_corrupt_files_give_a_clear_error_naming_it(tmp_path, capsys, make, expect):
    path = tmp_path / "input.mcap"
    make(path)
    rc, _, err = analyze(capsys, path)
    assert rc == 2 and expect in err and str(path) in err
    assert "Traceback" not in err


def test_missing_topics_are_named_with_what_the_file_has(tmp_path, capsys):
    spec = step_response()
    spec.setpoints = []
    path = write_flight(tmp_path / "nosetpoint.mcap", spec)
    rc, _, err = analyze(capsys, path)
    assert rc == 2 and "missing topic(s) altitude_setpoint" in err and "/sim/altitude" in err
    path = write_flight(tmp_path / "noalt.mcap", step_response(), true_altitude=False, lidar=False)
    rc, _, err = analyze(capsys, path)
    assert rc == 2 and "sim/altitude or range" in err and str(path) in err


def test_evaluate_reproduces_the_flown_pid_and_scores_another_mode(tmp_path, capsys):
    path = write_flight(tmp_path / "flight.mcap", pid_flight(0, mode="pid"))
    rc, out, _ = analyze(capsys, path, "--evaluate", "mode=pid", "--json", tmp_path / "e.json")
    assert rc == 0 and (tmp_path / "flight_eval_pid.png").exists()
    figs = json.loads((tmp_path / "e.json").read_text())[0]["figures"]
    assert figs["pid vs flown"]["mae_v"] == pytest.approx(0.0, abs=1e-9)
    assert figs["flown (pid) vs PID target"]["loss"] == pytest.approx(0.0, abs=1e-9)
    rc, out, _ = analyze(capsys, path, "--evaluate", "pd", "--plot", tmp_path / "pd.png",
                         "--json", tmp_path / "e.json")  # fmt: skip
    figs = json.loads((tmp_path / "e.json").read_text())[0]["figures"]
    assert rc == 0 and (tmp_path / "pd.png").exists() and "loss (eq. 5)" in out
    assert figs["pd vs PID target"]["loss"] > 0.01  # the integral term is missing
    rc, _, err = analyze(capsys, path, "--evaluate", "snn_full", "--pd-file", tmp_path / "no.json")
    assert rc == 2 and "no.json" in err


def test_evaluate_without_controller_error_uses_setpoint_minus_range(tmp_path):
    from blimp_snn_core.records.analyze import evaluate

    spec = pid_flight(2)
    spec.error = None
    ev = evaluate(load_flight(write_flight(tmp_path / "f.mcap", spec)), "pid")
    assert ev.error_source == "altitude_setpoint - range"
    assert ev.figures["pid vs flown"]["pearson"] > 0.99
    assert np.isfinite(ev.command).all()


def _thinned(spec, keep):
    from dataclasses import replace

    return replace(spec, t_ctl=spec.t_ctl[keep], error=spec.error[keep],
                   command=spec.command[keep],
                   terms={k: v[keep] for k, v in spec.terms.items()})  # fmt: skip


def test_a_flight_whose_controller_missed_ticks_says_so_and_sim_prints_it(tmp_path, capsys):
    """One command a tick is the controller's promise; a recording with a tenth of them
    missing (a paced loop behind its clock) gets a note, which ``blimp-snn sim``'s scoring
    prints with its figures. A whole one gets none."""
    from blimp_snn_ros.graph.loop import score

    full = pid_flight(3, 60.0)
    keep = np.arange(full.t_ctl.size) % 10 != 4
    whole = load_flight(write_flight(tmp_path / "sim_pid.mcap", full))
    assert not [n for n in whole.notes if "motor_command at" in n], whole.notes
    gappy = load_flight(write_flight(tmp_path / "gappy_pid.mcap", _thinned(full, keep)))
    (note,) = [n for n in gappy.notes if "motor_command at" in n]
    assert f"at {int(keep.sum())} of the {full.t_ctl.size} control" in note, note
    assert "missed ticks" in note, note
    capsys.readouterr()
    assert score(tmp_path / "gappy_pid.mcap", duration=60.0, h0=0.8, png=None) == 0
    assert "note: motor_command at" in capsys.readouterr().out


def test_a_controller_that_gives_its_period_keeps_the_grid_when_it_misses_many_ticks(tmp_path):
    """With 40 % of the ticks missing the spacing looks like a 6 Hz controller; the period
    our controller reports in /diagnostics keeps the grid at its 0.1 s, and the note counts
    the ticks missed. Without it the grid follows the spacing (another controller's rate)."""
    from dataclasses import replace

    full = replace(pid_flight(4, 60.0), period_s=0.1)
    keep = np.isin(np.arange(full.t_ctl.size) % 5, (0, 2, 3))
    said = load_flight(write_flight(tmp_path / "said_pid.mcap", _thinned(full, keep)))
    assert said.dt == 0.1
    ticks = full.t_ctl.size - np.flatnonzero(keep[::-1])[0]  # (first to last command kept)
    assert [n for n in said.notes
            if f"motor_command at {int(keep.sum())} of the {ticks} control ticks" in n]  # fmt: skip
    silent = load_flight(write_flight(tmp_path / "silent_pid.mcap",
                                      _thinned(replace(full, period_s=None), keep)))  # fmt: skip
    assert silent.dt > 0.15  # (read as a slower controller: nothing says otherwise)


def test_a_controller_that_starts_late_or_stops_early_missed_no_ticks(tmp_path):
    """Range and setpoint recorded for longer than the controller ran (a bag stopped after
    the launch, a controller up after the first setpoint): no missed-tick note."""
    full = pid_flight(5, 60.0)
    keep = (full.t_ctl > 3.0) & (full.t_ctl < 52.0)
    late = load_flight(write_flight(tmp_path / "late_pid.mcap", _thinned(full, keep)))
    assert not [n for n in late.notes if "motor_command at" in n], late.notes


def test_two_reported_periods_leave_the_grid_to_the_spacing_and_say_so(tmp_path):
    """Two controllers (or a restart with another dt_s) in one file: which period is this
    flight's is not recorded, so neither is taken; the note names both."""
    from dataclasses import replace

    spec = replace(pid_flight(7, 30.0), period_s=(0.05, 0.1))
    f = load_flight(write_flight(tmp_path / "two_pid.mcap", spec))
    assert f.dt == 0.1 and f.t.size > 250
    assert [n for n in f.notes if "more than one period_s" in n and "0.05, 0.1 s" in n], f.notes
    one = load_flight(write_flight(tmp_path / "one_pid.mcap", replace(spec, period_s=0.1)))
    assert not [n for n in one.notes if "period_s" in n], one.notes


@pytest.mark.parametrize("bad", ["fast", "nan", "-0.1", "0", "1e9", ""])
def test_a_malformed_period_in_the_diagnostics_is_ignored(tmp_path, bad):
    """A period_s that is not a number in (0, 10] s: the grid comes from the ticks, as
    for a recording without one."""
    from dataclasses import replace

    spec = replace(pid_flight(6, 30.0), period_s=bad)
    f = load_flight(write_flight(tmp_path / "bad_pid.mcap", spec))
    assert f.dt == 0.1 and f.t.size > 250


@pytest.mark.parametrize(
    "topic, wrong", [("range", "Float64"), ("sim/altitude", "Float64"),
                     ("altitude_setpoint", "Range")],
)  # fmt: skip
def test_a_contract_topic_of_another_type_is_refused_naming_it(tmp_path, capsys, topic, wrong):
    """A file whose range (or setpoint, or sim/altitude) holds another message type: one
    line naming the topic and both types, exit 2 (was an AttributeError traceback)."""
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float64

    from blimp_snn_core.records.bag import BagWriter
    from blimp_snn_core.records.flights import FlightError

    good = {"range": Range(range=1.0), "sim/altitude": PointStamped(),
            "altitude_setpoint": Float64(data=1.0)}  # fmt: skip
    bad = {"Float64": Float64(data=1.0), "Range": Range(range=1.0)}[wrong]
    path = tmp_path / "wrongtype_pid.mcap"
    with BagWriter(path, serialize=serialize_message) as bag:
        for k in range(30):
            for name, msg in good.items():
                bag.write_message("/" + name, bad if name == topic else msg, k * 100_000_000)
    with pytest.raises(FlightError, match=rf"/{topic} holds .*{wrong} messages, not "):
        load_flight(path)
    assert main(["analyze", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"/{topic} holds" in err and "Traceback" not in err


def test_non_finite_setpoints_are_dropped_with_a_note(tmp_path):
    """Another publisher's inf / nan on altitude_setpoint (our controller refuses them):
    dropped and counted, the figures from the finite ones (were inf rows and numpy
    warnings); none finite: one line, no traceback."""
    from dataclasses import replace

    from blimp_snn_core.records.flights import FlightError

    spec = pid_flight(8, 40.0)
    good = load_flight(write_flight(tmp_path / "good_pid.mcap", spec))
    extra = sorted([*spec.setpoints, (5.0, float("inf")), (12.0, float("nan"))])
    bad = load_flight(write_flight(tmp_path / "bad_pid.mcap", replace(spec, setpoints=extra)))
    assert [n for n in bad.notes if "2 non-finite values dropped" in n], bad.notes
    assert np.isfinite(bad.reference).all()
    np.testing.assert_array_equal(bad.reference, good.reference)
    none = [(t, float("inf")) for t, _ in spec.setpoints]
    with pytest.raises(FlightError, match="altitude_setpoint has no finite value"):
        load_flight(write_flight(tmp_path / "none_pid.mcap", replace(spec, setpoints=none)))


def test_a_plot_of_a_run_without_motor_command_says_so_without_a_warning(tmp_path, capsys):
    """No command recorded: the command panel says so (matplotlib warned 'No artists with
    labels found to put in legend' on stderr)."""
    import warnings
    from dataclasses import replace

    path = write_flight(tmp_path / "nocmd_pid.mcap", replace(pid_flight(9, 30.0), command=None))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        rc, _, err = analyze(capsys, path, "--plot", tmp_path / "p.png")
    assert rc == 0 and (tmp_path / "p.png").stat().st_size > 0
    assert "No artists" not in err


def test_a_second_flight_in_the_same_file_is_left_out_with_a_note(tmp_path, capsys):
    """A recorder left running while the simulation restarted wrote a second flight whose
    clock starts again at 0: sorted by log time the two interleaved into one flight with
    figures from neither. The first flight is analysed, as if recorded alone, and the
    note says what was left out."""
    first = step_response(overshoot=0.2, offset=0.03, duration=50.0)
    alone = write_flight(tmp_path / "alone.mcap", first)
    both = write_flight(tmp_path / "both.mcap", first,
                        then=step_response(overshoot=0.6, offset=0.1, duration=30.0))  # fmt: skip
    a, b = load_flight(alone), load_flight(both)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.altitude, b.altitude)
    np.testing.assert_array_equal(a.reference, b.reference)
    (note,) = [n for n in b.notes if "goes back" in n]
    assert "goes back by 50.0 s at 50.0 s into the recording" in note, note
    assert "only the first is read" in note and not [n for n in a.notes if "goes back" in n]
    rc, out, _ = analyze(capsys, both, "--json", tmp_path / "r.json")
    assert rc == 0 and "only the first is read" in out
    up = step_figures(json.loads((tmp_path / "r.json").read_text()))
    assert up["overshoot_m"] == pytest.approx(0.2, abs=0.006)  # (the second flew 0.6)


def test_reordering_between_topics_is_not_a_second_flight(tmp_path):
    """Receive order may lag log order a little across topics (rosbag2's threads): steps
    back under RESTART_BACK_S keep every message."""
    from blimp_snn_core.records.flights import RESTART_BACK_S, FirstFlight

    ff = FirstFlight()
    ns = [0, 10**9, int(2e9), int((2.0 - 0.9 * RESTART_BACK_S) * 1e9), int(3e9)]
    assert [ff.keep(n) for n in ns] == [True] * 5 and ff.note() is None
    assert not ff.keep(int((3.0 - 1.1 * RESTART_BACK_S) * 1e9)) and not ff.keep(int(9e9))
    assert "the 2 messages after the jump" in ff.note()


def test_non_finite_errors_and_altitudes_are_dropped_with_a_note(tmp_path):
    """Another publisher's NaN: on controller/error it made the re-evaluated PID NaN for the
    rest of the flight and a dataset that train refused; on sim/altitude it turned an
    8 cm overshoot into 0 (max(0, nan) is 0). Each is now dropped and counted."""
    from dataclasses import replace

    from blimp_snn_core.records.analyze import analyze_flight

    spec = step_response(overshoot=0.2, offset=0.03)
    spec.error = np.zeros(spec.t_ctl.size)
    good = load_flight(write_flight(tmp_path / "good.mcap", spec))
    alt, err = spec.altitude.copy(), spec.error.copy()
    alt[(spec.t_alt > 30.0) & (spec.t_alt < 30.3)] = np.nan  # (after the peak, in the hold)
    err[[40, 41, 200]] = [np.nan, np.inf, -np.inf]
    bad = load_flight(write_flight(tmp_path / "bad.mcap", replace(spec, altitude=alt, error=err)))
    assert [n for n in bad.notes if n.startswith("sim/altitude: 29 non-finite values dropped")]
    assert [n for n in bad.notes if n.startswith("controller/error: 3 non-finite values")]
    _t, e, _ = bad.error_signal()
    assert np.isfinite(e).all() and e.size == good.error_signal()[1].size - 3
    up = next(m for m in analyze_flight(bad).steps if m.direction == "up")
    ref = next(m for m in analyze_flight(good).steps if m.direction == "up")
    assert up.overshoot_m == pytest.approx(ref.overshoot_m) and up.overshoot_m > 0.19
