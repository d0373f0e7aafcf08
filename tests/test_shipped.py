"""The nets shipped in params/: what each is, that it loads, and the behaviour it was kept for.

docs/training.md has the figures these pins come from (measured there with more seeds).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from design_match import assert_same_design

from blimp_snn_core import behaviour as bh
from blimp_snn_core.controllers import (
    DEFAULT_I_FILE,
    DEFAULT_PD_FILE,
    SHIPPED,
    build_controller,
    default_file,
)
from blimp_snn_core.evaluation import CASES, fly_case, judge, run_row
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS
from blimp_snn_core.population import simulate
from blimp_snn_core.resources import params_dir
from blimp_snn_core.schedule import VALIDATION_HOLD_S, VALIDATION_LEVELS_M
from blimp_snn_core.spec import HIDDEN_TYPES

PAPER = [f"snn_{n}_{h}.json" for n, h in itertools.product(("pd", "i"), HIDDEN_TYPES)]


@pytest.mark.parametrize("name", PAPER)
def test_paper_data_nets_are_kept_unchanged_under_params_paper(name):
    cf = ControllerFile.load(params_dir() / "paper" / name)
    net, hidden = name[4:-5].split("_")
    assert (cf.net, cf.spec.hidden, cf.spec.connectivity) == (net, hidden, "pair")
    assert cf.spec.theta_floor is None  # format 1, upgraded: run exactly as trained
    assert cf.provenance["upgraded_from"].startswith("format 1")
    assert cf.provenance["generations"] >= 10000 and cf.provenance["dataset"]["count"] == 100


def test_every_snn_mode_has_its_shipped_files():
    assert SHIPPED["snn_pd"] == {"pd": DEFAULT_PD_FILE} == {"pd": "snn_pd_lif.json"}
    assert SHIPPED["pd_snn_i"] == {"i": "pd_snn_i_rlif.json"}
    assert DEFAULT_I_FILE == "snn_i_iwta.json"
    for mode, files in SHIPPED.items():
        for kind, name in files.items():
            assert default_file(kind, mode) == params_dir() / name
            cf = ControllerFile.load(params_dir() / name)
            assert cf.net == kind and cf.spec.theta_floor == 0.05
        build_controller(mode).step(0.3)


def test_single_nets_are_imitation_nets_of_the_behaviour_datasets():
    for name in (DEFAULT_PD_FILE, DEFAULT_I_FILE):
        p = ControllerFile.load(params_dir() / name).provenance
        assert p["dataset"]["recipe"] == "behaviour" and p["dataset"]["count"] == 100
        assert "CMA-ES" in p["optimizer"]["algorithm"]


def test_snn_full_pd_net_was_evolved_in_closed_loop_beside_its_frozen_integral_net():
    """Run 65 (docs/training.md, "Odd symmetry and heavier blimps"): run 47's PD net
    evolved on with take-off and held-down flights, the odd-symmetry hinge and blimps
    down to -15 g; run 47 itself came from the designed start (training/design.py)."""
    p = ControllerFile.load(params_dir() / SHIPPED["snn_full"]["pd"]).provenance
    assert p["method"].startswith("closed-loop evolution") and p["mode"] == "snn_full"
    assert p["fitness"]["definition"].endswith("fitness.fitness")
    assert p["generations"] >= 1000 and "i" in p["frozen"] and p["fitness"]["takeoff"] == 0.5
    assert p["fitness"]["held"] == 0.25 and p["pd_odd"] == 1.0
    assert p["fitness"]["ranges"]["buoyancy_g"] == [-15.0, 5.0]
    start = p["start"]["provenance"]  # run 47, beside the same frozen integral net
    assert start["method"].startswith("closed-loop evolution") and start["seed"] == 47
    assert start["start"]["provenance"]["d_scale"] > 0  # the designed start of run 47
    i = ControllerFile.load(params_dir() / SHIPPED["snn_full"]["i"]).provenance
    assert i["source"].startswith("designed")  # flown frozen beside it: the design itself


def test_snn_full_pd_net_keeps_the_sign_and_most_of_kd():
    """Run 65: the PD net keeps the sign of every held error and most of Kd on the
    triangles."""
    pd = bh.inspect_file(params_dir() / SHIPPED["snn_full"]["pd"])
    assert pd.check("pd_sign_10s").passed and pd.check("pd_sign_30s").passed
    assert pd.check("pd_grows").passed and pd.check("pd_damps").passed
    assert min(p.kd_v_s_m for p in pd.derivative) > 0.4 * REFERENCE_GAINS.kd


def test_snn_full_pd_net_pushes_both_ways_about_alike_and_beyond_the_integral_clamp():
    """Why run 65 replaced run 47: run 47's net pushed down with at most 2.4 V on any large
    negative error, less than the integral net's +3.3 V clamp, so a blimp held down 45 s
    or more climbed to the ceiling on release. Run 65's held map is near odd (inside the
    identity cost's free band: 0.2 V + 25 % of the mean) and pushes down harder than the
    clamp from -1 m on."""
    from blimp_snn_core.training.probes import ODD_FRAC, ODD_SLACK_V

    pd = bh.inspect_file(params_dir() / SHIPPED["snn_full"]["pd"])
    for e in (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0):
        up, down = pd.held_output(e, 30.0), -pd.held_output(-e, 30.0)
        assert abs(up - down) <= ODD_SLACK_V + ODD_FRAC * 0.5 * (up + down) + 0.1, e
    assert pd.held_output(-1.0, 30.0) < -3.3
    cf = ControllerFile.load(params_dir() / SHIPPED["snn_full"]["pd"])
    err = np.repeat(np.array([-3.0, -2.0, -1.5, -1.2])[:, None], 300, axis=1)
    held = simulate(cf.spec, cf.values[None], err).output[0, :, 100:].mean(axis=1)
    assert np.all(held < -3.3), held  # and beyond -1 m too, as far as the lidar reads


@pytest.mark.parametrize(("mode", "centred"), [("pd_snn_i", True), ("snn_full", False)])
def test_both_modes_ship_a_level_coded_integral_net_and_it_integrates(mode, centred):
    """``design --net i --e-sat 0.3`` (bit for bit but the least-squares decoder, which
    BLAS rounds per CPU: design_match): unevolved in pd_snn_i; in snn_full its
    first level placement (``--uncentred``), frozen while the PD nets of runs 47 and 65
    evolved beside it (docs/training.md). Every required check passes, the moving mean's part of
    i_rising included; it rises from 10 to 30 s on both signs, and beyond 0.3 m it
    integrates 0.3 m (conditional integration)."""
    from blimp_snn_core.training.design import E_SAT_M, designed_i

    path = params_dir() / SHIPPED[mode]["i"]
    cf = ControllerFile.load(path)
    assert (cf.spec.hidden, cf.spec.connectivity) == ("rlif", "full")
    assert_same_design(designed_i(e_sat=E_SAT_M, centred=centred), cf)
    assert cf.provenance["e_sat_m"] == E_SAT_M
    r = bh.inspect_file(path)
    assert r.passed and r.check("i_pulse_keeps").passed and r.check("zero_at_rest").passed
    for e in (0.1, 0.2, 0.3):  # rising from 10 s to 30 s, both signs
        assert r.held_output(e, 30.0) > r.held_output(e, 10.0) + 0.2
        assert r.held_output(-e, 30.0) < r.held_output(-e, 10.0) - 0.2
    for sign in (1.0, -1.0):  # 1 m integrates as 0.3 m: Ki 0.3 30 = 2.23 V, not the clamp
        assert r.held_output(sign * 1.0, 30.0) == pytest.approx(sign * 2.2, abs=0.15)


def test_shipped_pd_net_keeps_the_sign_of_every_held_error():
    r = bh.inspect_file(params_dir() / DEFAULT_PD_FILE)
    assert r.check("pd_sign_10s").passed and r.check("pd_sign_30s").passed
    assert r.check("pd_grows").passed
    # and its gain is of the PD's size at large errors (Kp e = +-2.97 V at 1 m)
    assert 2.0 < r.held_output(1.0, 30.0) <= 3.3 and -3.3 <= r.held_output(-1.0, 30.0) < -2.0


def test_shipped_integral_net_integrates_a_held_positive_error_and_holds_levels():
    r = bh.inspect_file(params_dir() / DEFAULT_I_FILE)
    assert r.check("i_level_e=+0.2").passed and r.check("i_level_e=-0.2").passed
    assert r.check("i_rising_e=+0.2").passed
    assert r.check("i_pulse_keeps").passed


def _figs(row: dict) -> dict:
    """One run's figures in the form :func:`evaluation.judge` takes (a mean of one seed)."""
    return {"ss_error_m": row["ss_error_m"], "max_overshoot_m": row["max_overshoot_m"],
            "contact_runs": int(row["contact_ticks"] > 0)}  # fmt: skip


def _fly(mode: str, case: str, seed: int = 0) -> dict:
    res = fly_case(build_controller(mode), CASES[case], seed, levels=VALIDATION_LEVELS_M,
                   hold_s=VALIDATION_HOLD_S)  # fmt: skip
    return run_row(res, CASES[case].params())


@pytest.mark.slow
@pytest.mark.parametrize("case", ["default", "buoyancy -10 g", "motor lag x3", "helium leak"])
def test_pd_snn_i_flies_1m_steps_both_ways_without_contact(case):
    """docs/training.md (5 seeds): 2.6 cm steady state on the default blimp, overshoot
    29 / 15 cm (PID 41 / 27), 20 of 21 cases (buoyancy +1 g: contact, below). Seed 0,
    judged as validate judges the seed means, against the PID on the same seed."""
    row, pid = _fly("pd_snn_i", case), _fly("pid", case)
    assert row["took_off"]
    verdict = judge(_figs(row), _figs(pid), default=case == "default")
    assert verdict["pass"], verdict


@pytest.mark.slow
def test_pd_snn_i_touches_the_floor_between_ticks_at_plus_1_g():
    """The one case pd_snn_i fails since contact is counted between ticks: at +1 g, seed 0,
    it touches the floor for a few substeps on a down-step (the tick altitude 2.9 mm), which
    a count of ticks at the floor missed (docs/training.md, "Closed-loop validation")."""
    from blimp_snn_core.metrics import contact

    case = CASES["buoyancy +1 g"]
    res = fly_case(build_controller("pd_snn_i"), case, 0, levels=VALIDATION_LEVELS_M,
                   hold_s=VALIDATION_HOLD_S)  # fmt: skip
    d = case.params().dynamics
    assert not contact(res.altitude, d.floor_m, d.ceiling_m).touched  # (at the ticks: none)
    assert run_row(res, case.params())["floor_ticks"] >= 1


@pytest.mark.slow
@pytest.mark.parametrize("case", ["default", "neutral", "buoyancy +1 g", "motor lag x3"])
def test_snn_full_flies_1m_steps_both_ways_without_contact(case):
    """docs/training.md's validation of run 65 (5 seeds), seed 0, with margin."""
    row = _fly("snn_full", case)
    assert row["contact_ticks"] == 0
    # means over 5 seeds 1.3 / 2.5 / 1.6 / 2.9 cm (motor lag x3: target max(3, PID 2.9 + 1))
    limit = {"default": 0.025, "neutral": 0.035, "buoyancy +1 g": 0.035, "motor lag x3": 0.045}
    assert row["ss_error_m"] < limit[case]
    pid = _fly("pid", case)  # the overshoot target, as validate judges it, on the same seed
    verdict = judge(_figs(row), _figs(pid), default=case == "default")
    assert verdict["pass"], verdict


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["snn_full", "pd_snn_i"])
@pytest.mark.parametrize("case", ["held down 30 s", "held down 100 s"])
def test_let_go_after_being_held_on_the_floor_the_nets_stay_within_the_target(mode, case):
    """docs/training.md (means over 5 seeds): held 30 s, snn_full 65 cm, pd_snn_i 68 cm,
    PID 99 cm (target 1.25 x 99 + 3 = 126); held 100 s (the integral at its clamp),
    snn_full 80 cm, pd_snn_i 112 cm, PID 110 cm (target 140; run 47's PD net, shipped
    before run 65, climbed to the ceiling: 200 cm). No contact. Both integral nets
    integrate at most 0.3 m of error, so 30 s on the floor winds them up less than the
    PID's. Seed 0, against the same target."""
    row, pid = _fly(mode, case), _fly("pid", case)
    assert row["contact_ticks"] == 0 and row["took_off"]
    assert row["max_overshoot_m"] <= 1.25 * pid["max_overshoot_m"] + 0.03
    assert row["ss_error_m"] < (0.045 if case == "held down 30 s" else 0.12)
