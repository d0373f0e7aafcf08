"""Closed-loop validation: variants change the blimp as named; tables and the CLI."""

from __future__ import annotations

import math

import pytest

from blimp_snn_core.cli import main
from blimp_snn_core.controllers import build_controller
from blimp_snn_core.evaluation import VARIANTS, default_table, spread_table, validate
from blimp_snn_core.plants import load_blimp_params


def test_variants_change_exactly_what_they_name():
    base = load_blimp_params(buoyancy="negative")
    heavy = VARIANTS["mass +30%"](base)
    assert heavy.dynamics.mass_kg == pytest.approx(1.3 * base.dynamics.mass_kg)
    assert heavy.dynamics.added_mass_kg == pytest.approx(1.3 * base.dynamics.added_mass_kg)
    assert heavy.actuator == base.actuator and heavy.lidar == base.lidar
    assert VARIANTS["buoyancy +1 g"](base).dynamics.net_buoyancy_g == 1.0
    assert VARIANTS["servo 1.0 s"](base).actuator.servo_reversal_time_s == 1.0
    assert VARIANTS["sensor delay +1"](base).lidar.delay_samples == base.lidar.delay_samples + 1
    drag, d0 = VARIANTS["drag -30%"](base).dynamics, base.dynamics
    assert drag.drag_quadratic_n_per_mps2 == pytest.approx(0.7 * d0.drag_quadratic_n_per_mps2)


def test_pid_beats_pd_on_the_heavy_blimp_in_every_listed_variant():
    ctl = {"pid": lambda: build_controller("pid"), "pd": lambda: build_controller("pd")}
    rows = validate(ctl, variants=["default", "buoyancy -10 g"], seeds=(0,))
    assert len(rows) == 4
    for v in ("default", "buoyancy -10 g"):
        pid = next(r for r in rows if r["controller"] == "pid" and r["variant"] == v)
        pd = next(r for r in rows if r["controller"] == "pd" and r["variant"] == v)
        # PD leaves the weight-induced offset; the integral removes it
        assert pid["steps_ss_error_m"] < 0.05 < pd["steps_ss_error_m"]
    assert all(not math.isnan(r["up_overshoot_m"]) for r in rows)
    table = default_table(rows)
    assert table.count("\n") == 3 and "| pid |" in table
    assert "buoyancy -10 g" in spread_table(rows)


def test_validate_command_writes_tables_and_plot(tmp_path, capsys):
    code = main(["validate", "--modes", "pid", "--seeds", "1", "--default-only",
                 "--out", str(tmp_path)])  # fmt: skip
    assert code == 0
    assert "| pid |" in capsys.readouterr().out
    assert (tmp_path / "validation.md").exists()
    assert (tmp_path / "validation.png").read_bytes().startswith(b"\x89PNG")


def test_validate_names_a_bad_mode(tmp_path, capsys):
    assert main(["validate", "--modes", "pid,bogus", "--out", str(tmp_path)]) == 2
    assert "'bogus'" in capsys.readouterr().err
