"""Closed-loop validation: schedule, cases (seen and unseen), contact, targets and the CLI."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

from blimp_snn_core.closed_loop import run_closed_loop
from blimp_snn_core.controllers import build_controller
from blimp_snn_core.evaluation import (
    CASES,
    GRAM_FORCE_N,
    VARIANTS,
    DrivenBlimp,
    default_table,
    fly_case,
    judge,
    run_row,
    run_validation,
    spread_table,
    validate,
)
from blimp_snn_core.plants import Actuator, Blimp, load_blimp_params
from blimp_snn_core.schedule import PAPER_LEVELS_M, VALIDATION_LEVELS_M, step_schedule
from blimp_snn_ros.cli import main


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
    out = capsys.readouterr().out
    assert "default" in out and "pid" in out and "reference" in out
    assert "pid" in (tmp_path / "validation.md").read_text()
    assert json.loads((tmp_path / "validation.json").read_text())["seeds"] == [0]
    assert (tmp_path / "validation.png").read_bytes().startswith(b"\x89PNG")


def test_validate_names_a_bad_mode(tmp_path, capsys):
    assert main(["validate", "--modes", "pid,bogus", "--out", str(tmp_path)]) == 2
    assert "'bogus'" in capsys.readouterr().err


class Zero:
    """A controller that never commands thrust."""

    dt = 0.1

    @property
    def terms(self) -> dict[str, float]:
        return {}

    def reset(self) -> None:
        pass

    def step(self, error: float) -> float:
        return 0.0


def test_validation_schedule_has_1_m_steps_both_ways_and_the_paper_schedule_stays():
    assert VALIDATION_LEVELS_M == (0.5, 1.0, 1.5, 0.5, 1.5, 1.0, 0.5)
    assert PAPER_LEVELS_M == (0.5, 1.0, 1.5, 1.0, 0.5)
    s = step_schedule(VALIDATION_LEVELS_M, 70.0)
    assert s.n == 7 * 700 and list(s.boundaries) == [700 * k for k in range(7)]
    steps = np.diff(VALIDATION_LEVELS_M)
    assert steps.max() == pytest.approx(1.0) and steps.min() == pytest.approx(-1.0)


def test_cases_cover_both_presets_every_variation_and_the_unseen_blimps():
    assert CASES["default"].buoyancy == "negative" and CASES["neutral"].buoyancy == "neutral"
    assert set(VARIANTS) - {"default"} <= set(CASES)
    unseen = {n for n, c in CASES.items() if c.unseen}
    assert unseen == {"thrust exponent 1.2", "thrust exponent 2.0", "motor lag x3",
                      "helium leak", "step force", "held down 30 s", "sensor delay +2"}  # fmt: skip
    assert not any(CASES[n].unseen for n in VARIANTS if n != "default")


def test_unseen_constants_change_the_plant():
    base = CASES["default"].params()
    assert CASES["motor lag x3"].params().actuator.motor_time_constant_s == pytest.approx(
        3 * base.actuator.motor_time_constant_s)  # fmt: skip
    assert CASES["sensor delay +2"].params().lidar.delay_samples == base.lidar.delay_samples + 2

    def thrust(name: str, u: float = 1.65) -> float:  # half the command, held 3 s
        act = Actuator(CASES[name].params().actuator)
        for _ in range(300):
            f = act.step(u, 0.01)
        return f

    # F = F_max (V / u_max)^n: at half command a lower exponent gives more thrust
    f12, f15, f20 = thrust("thrust exponent 1.2"), thrust("default"), thrust("thrust exponent 2.0")
    assert f12 == pytest.approx(0.3 * 0.5**1.2, rel=1e-3) and f20 == pytest.approx(0.3 * 0.25)
    assert f12 > f15 > f20
    assert thrust("thrust exponent 2.0", 3.3) == pytest.approx(thrust("default", 3.3))


def test_helium_leak_lowers_buoyancy_linearly_over_300_s_then_holds():
    case = CASES["helium leak"]
    params = case.params()
    plant = case.plant(params, 0.1, 0)
    assert isinstance(plant, DrivenBlimp)
    base = params.dynamics.net_buoyancy_n
    plant.reset(1.0)
    seen = []
    for _ in range(4000):
        seen.append(plant.state["net_buoyancy_n"])
        plant.step(0.0)
    seen = np.asarray(seen)
    assert seen[0] == pytest.approx(base)
    assert seen[1500] == pytest.approx(base - 1.5 * GRAM_FORCE_N)
    assert seen[3000:] == pytest.approx(base - 3.0 * GRAM_FORCE_N)
    assert np.all(np.diff(seen) <= 1e-15)
    plant.reset(1.0)  # a new run starts with the preset's buoyancy again
    assert plant.blimp.net_buoyancy_n == pytest.approx(base)


@pytest.mark.parametrize("name", ["held down 30 s", "held down 100 s"])
def test_held_down_keeps_the_blimp_on_the_floor_then_lets_go(name):
    case = CASES[name]
    run = fly_case(build_controller("pid"), case, 0)
    dist = run.plant_state["disturbance_n"]
    k = round(case.disturbance.end_s / 0.1)
    assert dist[:k] == pytest.approx(-40.0 * GRAM_FORCE_N) and np.all(dist[k:] == 0.0)
    floor = case.params().dynamics.floor_m
    assert np.all(run.altitude[:k] <= floor + 1e-9)  # the rotors (31 gf) cannot lift it
    assert run.altitude[k + 100 :].max() > 0.5  # let go, it climbs to its setpoint


def test_step_force_pulls_down_from_its_start_and_the_plain_blimp_is_unchanged():
    case = CASES["step force"]
    run = fly_case(build_controller("pid"), case, 0)
    dist = run.plant_state["disturbance_n"]
    k = round(case.disturbance.start_s / 0.1)
    assert np.all(dist[:k] == 0.0) and dist[k:] == pytest.approx(-2.0 * GRAM_FORCE_N)
    # driven by the Blimp's public attributes: the same plant with no forces flies the same
    params = CASES["default"].params()
    a = run_closed_loop(
        build_controller("pid"), Blimp(params, seed=3), step_schedule((0.5, 1.0), 20)
    )
    b = run_closed_loop(build_controller("pid"), DrivenBlimp(Blimp(params, seed=3)),
                        step_schedule((0.5, 1.0), 20))  # fmt: skip
    assert np.array_equal(a.altitude, b.altitude)


def test_contact_is_found_on_a_run_that_falls_to_the_floor():
    params = CASES["default"].params()
    run = fly_case(Zero(), "default", 0, h0=0.5)  # heavier than air, no thrust: it drops
    row = run_row(run, params)
    assert row["took_off"] and row["floor_ticks"] > 0 and row["ceiling_ticks"] == 0
    assert row["floor_ticks"] == row["contact_ticks"] == int(np.sum(run.altitude <= 1e-6))
    assert 0 < row["first_contact_s"] < 20
    grounded = run_row(fly_case(Zero(), "default", 0), params)  # from the floor: never lifts
    assert not grounded["took_off"] and grounded["floor_ticks"] == run.t.size


def test_targets_on_synthetic_numbers():
    pid = {"ss_error_m": 0.025, "max_overshoot_m": 0.20, "contact_runs": 0}

    def fig(ss: float, over: float, contact: int = 0) -> dict[str, float]:
        return {"ss_error_m": ss, "max_overshoot_m": over, "contact_runs": contact}

    ok = judge(fig(0.03, 0.20), pid, default=True)
    assert ok["pass"] and ok["ss_limit_m"] == 0.03 and not ok["ss_stretch_ok"]
    assert not judge(fig(0.031, 0.10), pid, default=True)["ss_ok"]
    assert not judge(fig(0.02, 0.201), pid, default=True)["overshoot_ok"]
    assert not judge(fig(0.01, 0.10, 1), pid, default=True)["pass"]
    # variations: ss <= max(3 cm, PID + 1 cm), overshoot <= 1.25 PID + 3 cm
    var = judge(fig(0.035, 0.28), pid, default=False)
    assert var["pass"] and var["ss_limit_m"] == pytest.approx(0.035)
    assert var["overshoot_limit_m"] == pytest.approx(0.28)
    assert not judge(fig(0.036, 0.10), pid, default=False)["ss_ok"]
    assert not judge(fig(0.02, 0.281), pid, default=False)["overshoot_ok"]
    small = {"ss_error_m": 0.005, "max_overshoot_m": 0.0, "contact_runs": 0}
    assert judge(fig(0.03, 0.03), small, default=False)["pass"]
    assert not judge(fig(math.nan, 0.0), pid, default=False)["pass"]


def test_pid_passes_its_own_targets_and_the_pd_misses_the_integral_ones():
    pd = functools.partial(build_controller, "pd")
    v = run_validation({"pd": pd}, cases=["default", "neutral", "helium leak", "step force"],
                       seeds=(0, 1), processes=2, trace_cases=())  # fmt: skip
    assert v.reference_added and v.controllers == ["pid", "pd"]
    assert len(v.runs) == 2 * 4 * 2
    for c in ("default", "neutral", "helium leak", "step force"):
        assert v.summary[("pid", c)]["judge"]["pass"], c
        assert v.summary[("pid", c)]["contact_runs"] == 0
    assert not v.summary[("pd", "default")]["judge"]["ss_ok"]  # weight offset without I
    assert not v.verdict("pd")["pass"] and "default" in v.verdict("pd")["failed"]
    serial = run_validation({"pd": pd}, cases=["step force"], seeds=(1,), processes=1,
                            trace_cases=())  # fmt: skip
    forked = next(r for r in v.runs if r["controller"] == "pd" and r["case"] == "step force"
                  and r["seed"] == 1)  # fmt: skip
    alone = serial.runs[-1]
    assert (alone["controller"], alone["seed"]) == ("pd", 1)
    assert {k: forked[k] for k in ("ss_error_m", "max_overshoot_m", "contact_ticks")} == {
        k: alone[k] for k in ("ss_error_m", "max_overshoot_m", "contact_ticks")}  # fmt: skip


def test_validate_quick_json_has_everything_and_strict_fails_a_weak_controller(tmp_path, capsys):
    js, png = tmp_path / "v.json", tmp_path / "v.png"
    code = main(["validate", "--quick", "--modes", "pid,pd", "--json", str(js), "--plot", str(png),
                 "--strict"])  # fmt: skip
    assert code == 1  # the PD misses the steady-state target on the heavy blimp
    out = capsys.readouterr().out
    assert "helium leak [unseen]" in out and "cases passed" in out
    data = json.loads(js.read_text())
    assert data["schedule"]["levels_m"] == list(VALIDATION_LEVELS_M)
    assert data["seeds"] == [0, 1]
    cases = {c["name"]: c for c in data["cases"]}
    assert cases["helium leak"]["unseen"] and not cases["neutral"]["unseen"]
    assert len(data["runs"]) == 2 * len(cases) * 2
    row = next(s for s in data["summary"] if s["controller"] == "pd" and s["case"] == "default")
    assert {"ss_error_m", "ss_error_worst_m", "overshoot_up_m", "overshoot_down_m",
            "settling_time_s", "contact_runs", "judge"} <= set(row)  # fmt: skip
    assert row["judge"]["pass"] is False
    assert data["verdict"]["pd"]["passed"] < data["verdict"]["pd"]["cases"] == len(cases)
    assert len(data["runs"][0]["steps"]) == len(VALIDATION_LEVELS_M)
    assert png.read_bytes().startswith(b"\x89PNG")
