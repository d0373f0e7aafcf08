"""The designed starts (training/design.py): a spiking PD within the paper's
architecture and bounds, whose held map follows Kp e and whose triangles show Kd."""

from __future__ import annotations

import numpy as np
import pytest
from design_match import assert_same_design

from blimp_snn_core import behaviour as bh
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS
from blimp_snn_core.training.design import (
    D_LEVELS_M,
    E_SAT_M,
    P_LEVELS_M,
    WIDE_D_LEVELS_M,
    designed_i,
    designed_pd,
)

KP, KD, KI = REFERENCE_GAINS.kp, REFERENCE_GAINS.kd, REFERENCE_GAINS.ki


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "pd.json"
    designed_pd().save(path)
    return bh.inspect_file(path)


def test_the_designed_net_is_a_valid_pd_lif_pair_file(tmp_path):
    cf = designed_pd()
    spec = cf.spec
    assert (cf.net, spec.hidden, spec.connectivity, spec.n_hid) == ("pd", "lif", "pair", 40)
    assert np.all(cf.values >= cf.spec.low) and np.all(cf.values <= cf.spec.high)
    back = ControllerFile.load(cf.save(tmp_path / "pd.json"))
    assert np.array_equal(back.values, cf.values)


def test_held_map_follows_kp_e_with_the_sign_of_every_error(report):
    assert report.passed
    for p in report.held:
        if 0.05 <= abs(p.error_m) <= 1.0:
            assert p.output_v == pytest.approx(KP * p.error_m, abs=0.1 + 0.06 * KP * abs(p.error_m))
    assert report.held_output(0.0, 30.0) == 0.0


def test_triangles_show_most_of_kd_and_the_pulse_leaves_nothing(report):
    kd = [p.kd_v_s_m for p in report.derivative]
    assert min(kd) > 0.6 * KD and max(kd) < 1.1 * KD
    assert report.check("pd_damps").passed
    # The step down at the pulse's end is a D kick (the delayed copies stop ~1.3 s late);
    # from 5 s on nothing is left: no memory, a PD and not a latch.
    after = dict(zip(report.pulse.after_s, report.pulse.output_v, strict=True))
    assert after[0.5] < -1.0 and abs(after[5.0]) < 1e-3 and abs(after[20.0]) < 1e-9


def test_levels_that_do_not_fill_the_pairs_or_leave_the_bounds_are_refused():
    with pytest.raises(ConfigError, match="encoder pairs"):
        designed_pd(p_levels=P_LEVELS_M[:-1])
    with pytest.raises(ConfigError, match="rise"):
        designed_pd(d_levels=tuple(reversed(D_LEVELS_M)))
    with pytest.raises(ConfigError, match="bounds"):
        designed_pd(d_scale=10.0)


def test_cli_writes_the_designed_file_and_refuses_a_gain_beyond_the_bounds(tmp_path, capsys):
    from blimp_snn_ros.cli import main

    out = tmp_path / "pd.json"
    assert main(["design", "--out", str(out)]) == 0
    assert np.array_equal(ControllerFile.load(out).values, designed_pd().values)
    assert main(["design", "--out", str(tmp_path / "x.json"), "--d-scale", "10"]) == 2
    assert "bounds" in capsys.readouterr().err and not (tmp_path / "x.json").exists()


# -- the designed integral net ---------------------------------------------------------


@pytest.fixture(scope="module")
def i_report(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "i.json"
    designed_i().save(path)
    return bh.inspect_file(path)


def _integral_net():
    from blimp_snn_core.snn import SNN

    cf = designed_i()
    return SNN(cf.spec, cf.spec.unflatten(cf.values))


@pytest.mark.parametrize("limit", [True, False])
def test_the_designed_integral_net_is_a_valid_pair_file(tmp_path, limit):
    cf = designed_i(limit=limit)
    spec = cf.spec
    hidden = "rlif" if limit else "iwta"
    assert (cf.net, spec.hidden, spec.connectivity, spec.n_hid) == ("i", hidden, "pair", 40)
    assert np.all(cf.values >= cf.spec.low) and np.all(cf.values <= cf.spec.high)
    back = ControllerFile.load(cf.save(tmp_path / "i.json"))
    assert np.array_equal(back.values, cf.values)


def test_the_integral_net_integrates_and_keeps_rising_on_both_signs(i_report):
    assert i_report.passed  # level 60-140 % at 30 s and a moving mean that never falls back
    for sign in (1.0, -1.0):
        got = i_report.held_output(sign * 0.2, 30.0)
        assert got == pytest.approx(sign * KI * 0.2 * 30.0, rel=0.1)
        rising = i_report.check(f"i_rising_e={sign * 0.2:+g}")
        assert "falls at most 0.0" in rising.detail  # below 0.1 V: a tenth of the allowance
    assert i_report.held_output(0.0, 30.0) == 0.0
    # An integrator keeps its level once the error is back to 0.
    assert all(0.9 <= u / i_report.pulse.target_level_v <= 1.15 for u in i_report.pulse.output_v)


def test_the_integral_net_follows_the_pids_integral_and_is_odd_in_the_error():
    from blimp_snn_core.behaviour import run
    from blimp_snn_core.pid import Integral

    rng = np.random.default_rng(0)
    e = np.repeat(rng.uniform(-0.6, 0.6, 40), 25) + rng.normal(0, 0.03, 1000)
    net = _integral_net()
    u = run(net, e)
    net.reset()
    assert np.array_equal(run(net, -e), -u)  # the pairs mirror each other exactly
    pid = Integral()
    ui = np.array([pid.step(x) for x in e])
    assert np.ptp(ui) > 1.5  # the sequence sweeps the integral over a wide range
    assert np.abs(u - ui).max() < 0.3 and np.sqrt(np.mean((u - ui) ** 2)) < 0.12


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_integral_net_stops_at_the_clamp_and_comes_back_at_once(sign):
    """A minute at +-1 m: the count stops at the clamp (as the PID's clamped integral),
    so the output starts back the moment the error reverses; without the limiters it
    stays at the clamp for as long as it wound up."""
    from blimp_snn_core.snn import SNN

    held = np.full(600, sign * 1.0)
    back = np.full(150, -sign * 0.3)
    e = np.concatenate([held, back])
    out, count = {}, {}
    for limit in (True, False):
        cf = designed_i(limit=limit)
        net = SNN(cf.spec, cf.spec.unflatten(cf.values))
        out[limit] = sign * np.array([net.step(x) for x in e[:600]])
        count[limit] = sign * net.i_hid[0] / 0.07  # hidden 0's current / its weight
        out[limit] = np.concatenate([out[limit], sign * np.array([net.step(x) for x in back])])
    lim, free = out[True], out[False]
    clamp = REFERENCE_GAINS.i_clamp
    at_clamp = clamp / (REFERENCE_GAINS.ki * REFERENCE_GAINS.dt)  # 133 counts
    assert abs(count[True] - at_clamp) <= 3 and count[False] > 4 * at_clamp
    assert lim[550:600].mean() == pytest.approx(clamp, abs=0.25)  # the staircase's top
    # 5 s of -0.3 m takes the PID's integral back by Ki 0.3 5 = 0.37 V
    drop = lim[595:600].mean() - lim[645:650].mean()
    assert drop == pytest.approx(REFERENCE_GAINS.ki * 0.3 * 5.0, abs=0.12)
    assert free[645:650].mean() >= free[595:600].mean() >= clamp  # still wound up


def test_the_integral_net_holds_its_count_exactly_at_zero_error():
    net = _integral_net()
    for _ in range(150):
        net.step(0.3)
    current = net.i_hid.copy()
    held = np.array([net.step(0.0) for _ in range(600)])
    assert np.array_equal(net.i_hid, current)  # the count is held exactly: no leak at all
    # A level whose current lies between theta and 2 theta fires every other tick: the
    # output repeats every 2 ticks after the decoder settles, so its mean is held too.
    assert np.array_equal(held[52:], held[50:-2]) and np.mean(held[-10:]) > 1.0


def test_beside_the_classic_pd_it_flies_the_default_blimp_like_the_pid():
    from blimp_snn_core import evaluation as ev
    from blimp_snn_core.controllers import SpikingController, SumController
    from blimp_snn_core.pid import PD, PID

    rows = {}
    for name in ("pid", "net"):
        out = []
        for seed in (0, 1):
            if name == "pid":
                c = PID(REFERENCE_GAINS)
            else:
                parts = [PD(REFERENCE_GAINS), SpikingController(_integral_net(), "i")]
                c = SumController(parts, REFERENCE_GAINS.u_max)
            r = ev.fly_case(c, "default", seed)
            out.append(ev.run_row(r, ev.CASES["default"].params()))
        rows[name] = {k: np.mean([o[k] for o in out]) for k in ("ss_error_m", "max_overshoot_m")}
        assert all(o["contact_ticks"] == 0 for o in out)
    assert rows["net"]["ss_error_m"] <= rows["pid"]["ss_error_m"] + 0.01
    assert rows["net"]["max_overshoot_m"] <= 1.25 * rows["pid"]["max_overshoot_m"]


def test_cli_writes_the_designed_integral_file(tmp_path):
    from blimp_snn_ros.cli import main

    out = tmp_path / "i.json"
    assert main(["design", "--net", "i", "--out", str(out)]) == 0
    assert np.array_equal(ControllerFile.load(out).values, designed_i().values)


def test_uneven_derivative_levels_weigh_each_pulse_by_its_range(tmp_path):
    from blimp_snn_ros.cli import main

    levels = "0.05,0.15,0.3,0.5,0.75"
    out = tmp_path / "pd.json"
    assert main(["design", "--out", str(out), "--d-levels", levels]) == 0
    cf = ControllerFile.load(out)
    assert np.array_equal(cf.values, designed_pd(d_levels=WIDE_D_LEVELS_M).values)
    dec = cf.spec.unflatten(cf.values)["dec_w"]
    fast = np.abs(dec[2 * len(P_LEVELS_M) :: 4])  # the +e fast copy of each D level
    assert fast / fast[0] == pytest.approx([1.0, 1.25, 1.75, 2.25, 2.5])  # widths 0.1-0.25 m


def test_cli_refuses_levels_that_are_not_numbers(capsys):
    from blimp_snn_ros.cli import main

    assert main(["design", "--out", "x.json", "--d-levels", "0.05,abc"]) == 2
    assert "comma-separated list of metres: '0.05,abc'" in capsys.readouterr().err


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_level_coded_net_integrates_the_clipped_error_both_ways(sign):
    """e_sat = 0.3 m: Ki x e below 0.3 m and Ki x 0.3 m beyond it (conditional
    integration); back at e = 0 it holds what it has, with nothing kept from the
    saturation (the encoders have no memory)."""
    from blimp_snn_core.snn import SNN

    cf = designed_i(e_sat=E_SAT_M)
    assert (cf.spec.hidden, cf.spec.connectivity) == ("rlif", "full")
    assert np.all(cf.values >= cf.spec.low) and np.all(cf.values <= cf.spec.high)
    for e, rate in ((0.2, 0.2), (0.5, 0.3), (1.0, 0.3)):
        net = SNN(cf.spec, cf.spec.unflatten(cf.values))
        u = sign * np.array([net.step(sign * e) for _ in range(300)])  # 30 s
        assert u[95:100].mean() == pytest.approx(KI * rate * 10.0, abs=0.1)
        assert u[-5:].mean() == pytest.approx(KI * rate * 30.0, rel=0.05)
        held = sign * np.array([net.step(0.0) for _ in range(100)])
        assert held[-10:].mean() == pytest.approx(u[-5:].mean(), abs=0.09)  # half a step
    net = SNN(cf.spec, cf.spec.unflatten(cf.values))
    assert not any(net.step(0.0) for _ in range(100))  # at rest: 0 V


def test_the_level_coded_net_is_odd_in_the_error_and_stops_at_the_clamp():
    from blimp_snn_core.behaviour import run
    from blimp_snn_core.snn import SNN

    cf = designed_i(e_sat=E_SAT_M)
    net = SNN(cf.spec, cf.spec.unflatten(cf.values))
    rng = np.random.default_rng(1)
    e = np.repeat(rng.uniform(-0.6, 0.6, 40), 25) + rng.normal(0, 0.03, 1000)
    u = run(net, e)
    net.reset()
    assert np.array_equal(run(net, -e), -u)
    net.reset()
    wound = run(net, np.full(1200, 0.5))  # 2 min at 0.5 m: Ki 0.3 120 = 8.9 V unclamped
    assert wound[-50:].mean() == pytest.approx(REFERENCE_GAINS.i_clamp, abs=0.25)
    back = np.array([net.step(-0.3) for _ in range(50)])  # stopped at the clamp: back at once
    assert wound[-5:].mean() - back[-5:].mean() == pytest.approx(KI * 0.3 * 5.0, abs=0.12)


def test_a_bad_e_sat_is_refused():
    for bad in (0.0, 0.6, float("nan"), "0.3"):
        with pytest.raises(ConfigError, match="e_sat"):
            designed_i(e_sat=bad)
    with pytest.raises(ConfigError, match="limiters"):
        designed_i(e_sat=0.3, limit=False)


def test_the_default_integral_design_is_the_one_run_44_flew_frozen():
    """The rate-coded design, the net run 44 froze (a file the report does not rewrite):
    bit for bit but the least-squares decoder (BLAS rounds per CPU: design_match); a change
    of the level code must not move it."""
    from blimp_snn_core.resources import params_dir

    stored = params_dir().parent / "docs" / "training_runs" / "evolve_d6_fz_s44"
    if not (stored / "snn_i_rlif.json").exists():
        pytest.skip("docs/training_runs is not beside this params/")
    assert_same_design(designed_i(), ControllerFile.load(stored / "snn_i_rlif.json"))


def _mean_count_m(cf, e: float, ticks: int = 400) -> float:
    """Held e: the count of the sum, in metres of error per tick (hidden 0's current)."""
    from blimp_snn_core.snn import SNN

    net = SNN(cf.spec, cf.spec.unflatten(cf.values))
    for _ in range(ticks):
        net.step(e)
    w = cf.spec.unflatten(cf.values)["hid_w"][0, 0]  # + weight per count
    spacing = cf.provenance["e_sat_m"] / (cf.spec.n_enc // 2)
    return float(net.i_hid[0] / w * spacing / ticks)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_centred_levels_count_e_to_half_a_level_the_first_placement_overcounts(sign):
    centred, first = designed_i(e_sat=E_SAT_M), designed_i(e_sat=E_SAT_M, centred=False)
    for e in np.linspace(0.0, 0.29, 30):  # a grid off the half-step edges too
        got = sign * _mean_count_m(centred, sign * e)
        assert abs(got - e) <= 0.0075 + 1e-9, e  # half of 1.5 cm
    for e in (0.31, 0.4, 1.0):  # saturated (top level at 0.305 m): 20 x 1.5 cm a tick
        assert sign * _mean_count_m(centred, sign * e) == pytest.approx(0.3)
    assert sign * _mean_count_m(first, sign * 0.01) == pytest.approx(0.015)  # 1.5x at 1 cm
    assert sign * _mean_count_m(first, sign * 0.05) == pytest.approx(0.06)  # 1.2x at 5 cm


def test_cli_writes_the_level_coded_integral_file_and_refuses_a_bad_e_sat(tmp_path, capsys):
    from blimp_snn_ros.cli import main

    out = tmp_path / "i.json"
    assert main(["design", "--net", "i", "--e-sat", "0.3", "--out", str(out)]) == 0
    assert np.array_equal(ControllerFile.load(out).values, designed_i(e_sat=0.3).values)
    assert "R-LIF/full" in capsys.readouterr().out
    assert main(["design", "--net", "i", "--e-sat", "0.9", "--out", str(out)]) == 2
    assert "e_sat" in capsys.readouterr().err
    assert main(["design", "--net", "i", "--uncentred", "--out", str(out)]) == 2
    assert "needs e_sat" in capsys.readouterr().err


def test_uncentred_is_the_shipped_snn_full_integral_net(tmp_path):
    """Bit for bit but the least-squares decoder, which BLAS rounds per CPU (design_match)."""
    from blimp_snn_core.controllers import SHIPPED
    from blimp_snn_core.resources import params_dir
    from blimp_snn_ros.cli import main

    out = tmp_path / "i.json"
    assert main(["design", "--net", "i", "--e-sat", "0.3", "--uncentred", "--out", str(out)]) == 0
    shipped = ControllerFile.load(params_dir() / SHIPPED["snn_full"]["i"])
    assert_same_design(ControllerFile.load(out), shipped)


P_TOP_LEVELS = (0.025, 0.075, 0.125, 0.2, 0.3, 0.45, 0.75, 1.1)
WIDE6 = (0.05, 0.15, 0.3, 0.5, 0.7, 0.95)


def _held(cf: ControllerFile, e: float, ticks: int = 100) -> float:
    net = cf.build()
    out = [net.step(e) for _ in range(ticks)]
    return float(np.mean(out[-10:]))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_p_top_holds_kp_times_it_beyond_the_last_level_both_ways(sign):
    from blimp_snn_core.training.design import designed_pd

    top = designed_pd(p_levels=P_TOP_LEVELS, d_levels=WIDE6, p_top_m=1.5)
    default = designed_pd(p_levels=P_TOP_LEVELS, d_levels=WIDE6)
    kp = REFERENCE_GAINS.kp
    for e in (1.2, 1.5, 2.5):  # beyond the last level: Kp x 1.5 m, more than the clamp
        assert sign * _held(top, sign * e) == pytest.approx(kp * 1.5, rel=0.02)
    assert kp * 1.5 > 3.3 + 1.0  # the integral's clamp, with a volt to spare
    # below the last level the two designs are the same net, bit for bit
    for e in (0.05, 0.3, 0.6, 1.0):
        assert _held(top, sign * e) == _held(default, sign * e)
    # the old rule on run 47's start (its last level at 0.9 m) tops out under the clamp
    d6 = designed_pd(p_levels=(0.025, 0.075, 0.125, 0.2, 0.3, 0.45, 0.65, 0.9), d_levels=WIDE6)
    assert sign * _held(d6, sign * 1.5) < 3.3
    assert top.provenance["p_top_m"] == 1.5 and "p_top_m" not in default.provenance


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1.0, 1.7, 3.0, True, "1.5"])
def test_a_bad_p_top_is_refused(bad):
    from blimp_snn_core.training.design import designed_pd

    with pytest.raises(ConfigError, match="p_top_m"):
        designed_pd(p_levels=P_TOP_LEVELS, d_levels=WIDE6, p_top_m=bad)
