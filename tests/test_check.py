"""`blimp-snn check`: passes a run within the scenario's thresholds, fails naming each one broken.

Synthetic recordings (tests/flight_files.py) fly the shipped scenario's schedule with a known
response: a first-order approach to each setpoint (tau 1.5 s) plus an optional overshoot bump.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from flight_files import FlightSpec, write_flight

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.records.analyze import cut_flight
from blimp_snn_core.records.scenario import THRESHOLDS, load_scenario
from blimp_snn_ros.cli import main

pytest.importorskip("mcap_ros2")
SHIPPED = load_scenario()


def scenario_run(
    path: Path, *, overshoot_up: float = 0.0, stuck_at: float | None = None,
    duration: float | None = None, mode: str | None = None,
) -> Path:  # fmt: skip
    """The shipped scenario flown by a first-order blimp; ``stuck_at``: it never leaves it."""
    levels, hold = SHIPPED.levels, SHIPPED.hold_s
    end = duration if duration is not None else hold * len(levels) + 1.0
    t = np.round(np.arange(0.0, end, 0.02), 6)
    y = np.full(t.size, levels[0])
    prev = levels[0]
    for j, level in enumerate(levels):
        s = t - j * hold
        seg = s >= 0
        up = level > prev
        bump = overshoot_up * np.exp(-(((s - 3.0) / 1.0) ** 2)) if up else 0.0
        y = np.where(seg, level + (prev - level) * np.exp(-np.clip(s, 0, None) / 1.5) + bump, y)
        prev = level
    if stuck_at is not None:
        y = np.full(t.size, stuck_at)
    t_ctl = np.round(np.arange(0.05, end, 0.1), 6)
    ref = np.array([levels[min(int(x // hold), len(levels) - 1)] for x in t_ctl])
    err = ref - np.interp(t_ctl, t, y)
    setpoints = [(j * hold, v) for j, v in enumerate(levels) if j * hold < end]
    spec = FlightSpec(setpoints, t, y, t_ctl, err, np.ones(t_ctl.size),
                      mode=mode or SHIPPED.mode)  # fmt: skip
    return write_flight(path, spec)


def check(*args: str | Path) -> int:
    return main(["check", *map(str, args)])


def test_a_run_within_every_threshold_passes(tmp_path, capsys):
    run = scenario_run(tmp_path / "good.mcap")
    assert check(run, "--json", tmp_path / "c.json") == 0
    out = capsys.readouterr().out
    assert "check passed" in out
    for key in SHIPPED.thresholds:
        assert f"  {key}" in out and "FAILED" not in out
    verdict = json.loads((tmp_path / "c.json").read_text())["check"]
    assert verdict["passed"] is True and verdict["failures"] == []


@pytest.mark.parametrize("where", ["a_folder", "a_file/x.json"])
def test_an_unusable_json_path_exits_2_naming_it(tmp_path, capsys, where):
    """--json at a folder, or under a file: one line naming the path (was a traceback)."""
    run = scenario_run(tmp_path / "good.mcap")
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "a_file").write_text("x")
    assert check(run, "--json", tmp_path / where) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / where) in err and "Traceback" not in err


def test_an_overshoot_past_the_limit_fails_naming_the_threshold_and_segment(tmp_path, capsys):
    limit = SHIPPED.thresholds["max_overshoot_m"]
    run = scenario_run(tmp_path / "over.mcap", overshoot_up=limit + 0.1)
    assert check(run, "--json", tmp_path / "c.json") == 1
    out = capsys.readouterr().out
    assert "check FAILED (1):" in out
    assert "- max_overshoot_m: segment 1 (up 0.50->1.00 m) overshoot_m = " in out
    assert f"> {limit:.3f} m" in out
    verdict = json.loads((tmp_path / "c.json").read_text())["check"]
    assert verdict["passed"] is False and verdict["failures"][0].startswith("max_overshoot_m")


def test_a_blimp_that_never_climbs_fails_settling_and_steady_state(tmp_path, capsys):
    assert check(scenario_run(tmp_path / "floor.mcap", stuck_at=0.5)) == 1
    out = capsys.readouterr().out
    assert "- max_settling_time_s: segment 1 (up 0.50->1.00 m) never settled" in out
    assert "- max_rise_time_s: segment 1 (up 0.50->1.00 m) never reached 90 %" in out
    assert "- max_ss_error_m: segment 1 (up 0.50->1.00 m) ss_error_m = 0.500 m" in out


def test_a_recording_of_another_mode_fails_on_mode(tmp_path, capsys):
    other = "pd" if SHIPPED.mode != "pd" else "pid"
    assert check(scenario_run(tmp_path / "m.mcap", mode=other)) == 1
    out = capsys.readouterr().out
    assert f"- mode: the recording flew {other!r}" in out
    assert f"the scenario asks for {SHIPPED.mode!r}" in out


def test_a_recording_short_of_the_schedule_fails_on_coverage_and_setpoints(tmp_path, capsys):
    assert check(scenario_run(tmp_path / "short.mcap", duration=SHIPPED.hold_s * 1.5)) == 1
    out = capsys.readouterr().out
    assert f"- coverage: the recording holds {SHIPPED.hold_s * 1.5:.1f} s" in out
    assert "- setpoints: the recording flew" in out


def test_cut_flight_keeps_only_the_schedule(tmp_path):
    from blimp_snn_core.records.flights import load_flight

    f = load_flight(scenario_run(tmp_path / "long.mcap", duration=SHIPPED.duration_s + 20))
    cut = cut_flight(f, SHIPPED.duration_s)
    assert cut.t.size == round(SHIPPED.duration_s / f.dt)
    assert cut.boundaries.tolist() == f.boundaries.tolist()[: len(SHIPPED.levels)]
    assert all(v.size == cut.t.size for v in (cut.reference, cut.altitude, cut.command))


def _scenario_copy(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(SHIPPED.path.read_text())
    edit(data)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_tighter_scenario_file_is_what_decides(tmp_path, capsys):
    run = scenario_run(tmp_path / "good.mcap")
    path = _scenario_copy(tmp_path, lambda d: d["check"]["ros__parameters"]["thresholds"]
                          .update(max_rise_time_s=0.5))  # fmt: skip
    assert check(run, "--scenario", path) == 1
    assert "- max_rise_time_s: segment 1 (up 0.50->1.00 m) rise_time_s = " in (
        capsys.readouterr().out
    )


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d["check"]["ros__parameters"]["thresholds"].update(max_wobble_m=1.0),
         "check.thresholds.max_wobble_m: unknown threshold"),
        (lambda d: d["check"]["ros__parameters"]["thresholds"].update(max_overshoot_m="big"),
         "check.thresholds.max_overshoot_m: must be a number"),
        (lambda d: d.pop("check"), "check: missing"),
        (lambda d: d["setpoint"]["ros__parameters"].update(levels=[]), "setpoint.levels"),
        (lambda d: d["controller"]["ros__parameters"].update(mode="snn"), "controller.mode"),
        # (a misspelt key fell back to its default: band_mm: 0.10 checked a 0.05 m band)
        (lambda d: d["check"]["ros__parameters"].update(band_mm=0.1),
         "check.band_mm: unknown key; known: thresholds, band_m"),
        (lambda d: d["setpoint"]["ros__parameters"].update(levels=[0.5, 1.0, 1.0]),
         "setpoint.levels[2]: 1 repeats the level before it"),
    ],
    ids=["unknown-threshold", "not-a-number", "no-check", "no-levels", "bad-mode",
         "unknown-check-key", "repeated-level"],
)  # fmt: skip
def test_a_malformed_scenario_is_exit_2_naming_file_and_field(tmp_path, capsys, edit, field):
    path = _scenario_copy(tmp_path, edit)
    assert check(tmp_path / "absent.mcap", "--scenario", path) == 2
    err = capsys.readouterr().err
    assert f"{path}: {field}" in err


def test_a_missing_recording_is_exit_2_naming_it(tmp_path, capsys):
    assert check(tmp_path / "nothing.mcap") == 2
    assert f"{tmp_path / 'nothing.mcap'}: no such file" in capsys.readouterr().err


def test_the_shipped_scenario_has_a_limit_for_every_figure_with_a_unit():
    assert set(SHIPPED.thresholds) == set(THRESHOLDS)
    assert all(math.isfinite(v) and v > 0 for v in SHIPPED.thresholds.values())
    assert SHIPPED.duration_s <= 150, "keep the scenario short: it runs in make test"
    with pytest.raises(ConfigError, match="cannot read the scenario"):
        load_scenario("/nonexistent/scenario.yaml")
