"""Identity cost of evolution: zero for the controller a net stands for, positive for
what evolution turned nets into (negative proportional, latch, leak, wrong sign)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")

from blimp_snn_core.behaviour import run
from blimp_snn_core.dataset import target_gains, targets
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS
from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import NetSpec
from blimp_snn_core.training import probes as P

KI = REFERENCE_GAINS.ki  # V per m s: the integral target is Ki * integral(e dt)
KP = REFERENCE_GAINS.kp
P0 = 1 + 2 * len(P.I_ERRORS_M)
"""Index of the first integral pulse probe (row 0 is the zero probe, then the held pairs)."""


def row(pr: P.Probes, e: float) -> int:
    """Index of the probe holding error ``e`` throughout."""
    return int(np.flatnonzero(np.all(np.isclose(pr.errors, e), axis=1))[0])


def i_like(gain: float = 1.0, leak_s: float = np.inf) -> np.ndarray:
    """(1, S, T) outputs on the probes of a ``gain`` x Ki integrator, leaky if ``leak_s``."""
    pr = P.probes("i")
    out = np.zeros_like(pr.errors)
    for k in range(1, out.shape[1] + 1):
        prev = out[:, k - 2] if k > 1 else 0.0
        out[:, k - 1] = prev * np.exp(-P.DT / leak_s) + gain * KI * pr.errors[:, k - 1] * P.DT
    return out[None]


def test_the_targets_themselves_cost_nothing():
    for kind in ("pd", "i"):
        pr = P.probes(kind)
        assert P.COSTS[kind](pr.targets[None], pr)[0] == 0.0


def test_pd_cost_charges_a_wrong_sign_and_silence_but_not_another_gain():
    pr = P.probes("pd")
    half_gain = 0.5 * pr.targets
    assert P.pd_cost(half_gain[None], pr)[0] == 0.0  # the gain is the loop's choice
    assert P.pd_cost(-pr.targets[None], pr)[0] > 0.5
    silent = P.PD_MARGIN_V + P.PD_KD_BAND[0] * target_gains("pd").kd * 2 * np.mean(pr.speeds)
    assert P.pd_cost(np.zeros((1, *pr.errors.shape)), pr)[0] == pytest.approx(silent)
    # one wrong sign at -0.05 m only, everything else right: still charged
    bad = pr.targets.copy()
    bad[row(pr, -0.05)] = -bad[row(pr, -0.05)]
    assert P.pd_cost(bad[None], pr)[0] > 0.0


def test_pd_cost_charges_a_pd_without_derivative_or_with_far_too_much():
    """v4: every PD net imitation and evolution made had no D (apparent Kd ~ 0)."""
    pr = P.probes("pd")
    g = target_gains("pd")
    p_only = np.stack([targets("pd", e, dataclasses.replace(g, kd=0.0)) for e in pr.errors])
    assert P.pd_cost(p_only[None], pr)[0] > 0.3
    low_d = np.stack([targets("pd", e, dataclasses.replace(g, kd=0.5 * g.kd)) for e in pr.errors])
    assert P.pd_cost(low_d[None], pr)[0] == 0.0  # inside the band: the loop's choice
    high_d = np.stack([targets("pd", e, dataclasses.replace(g, kd=3 * g.kd)) for e in pr.errors])
    assert P.pd_cost(np.clip(high_d, -3.3, 3.3)[None], pr)[0] > 0.0


def test_pd_cost_charges_an_output_that_falls_as_the_error_grows():
    pr = P.probes("pd")
    falling = np.sign(pr.errors) * (1.2 - np.abs(pr.errors))  # right sign, wrong shape
    assert P.pd_cost(falling[None], pr)[0] > 0.0


def test_i_cost_accepts_the_band_and_refuses_what_evolution_made():
    pr = P.probes("i")
    assert P.i_cost(i_like(1.0 - 0.9 * P.I_BAND), pr)[0] == 0.0
    assert P.i_cost(i_like(1.0 + 0.9 * P.I_BAND), pr)[0] == 0.0
    assert P.i_cost(i_like(0.4), pr)[0] > 0.0
    negative_p = -KP * pr.errors  # the shipped run-6 I net's behaviour
    assert P.i_cost(negative_p[None], pr)[0] > 0.5
    leaky = i_like(1.0, leak_s=10.0)  # keeps rising while held only near the start
    assert P.i_cost(leaky, pr)[0] > 0.1
    latch = np.sign(pr.errors) * 0.74  # jumps to a level and stays
    latch[P0:] = np.sign(pr.errors[P0:, :1]) * 0.74  # pulses: held after the pulse too
    assert P.i_cost(latch[None], pr)[0] > 0.1


def test_i_cost_charges_an_integrator_that_pushes_against_a_large_error():
    """Run 8's net: right up to 0.4 m, +0.65 V at e = -0.5 m (its up-steps overshot)."""
    pr = P.probes("i")
    good = np.clip(i_like(), -3.3, 3.3)
    assert P.i_cost(good, pr)[0] == 0.0
    bad = good.copy()
    large_neg = np.flatnonzero(pr.errors[:, 0] <= -0.7)
    assert large_neg.size == len(P.I_LARGE_ERRORS_M)
    bad[0, large_neg] = 0.65  # the wrong sign while a large negative error is held
    assert P.i_cost(bad, pr)[0] > 0.1


def test_i_cost_charges_a_fall_while_the_error_is_held():
    pr = P.probes("i")
    out = i_like()
    n = out.shape[-1]
    out[0, row(pr, 0.1), n // 2:] -= 0.3  # +0.1 m held: drops 0.3 V half way
    clean = P.i_cost(i_like(), pr)[0]
    assert P.i_cost(out, pr)[0] > clean


def test_i_cost_charges_one_short_dip_beyond_the_check_but_not_jitter_inside_it():
    """v5: the largest fall of the 10-tick moving mean per probe, as `inspect` judges it.
    A 0.15 V dip for 1 s is what runs 10 and 13 did; a 0.05 V one is spike jitter."""
    pr = P.probes("i")
    clean = P.i_cost(i_like(), pr)[0]
    for depth, charged in ((0.05, False), (0.15, True)):
        out = i_like()
        out[0, row(pr, 0.2), 150:160] -= depth  # +0.2 m held, at 15 s
        assert bool(P.i_cost(out, pr)[0] > clean) is charged, depth


@pytest.mark.parametrize("kind", ["pd", "i"])
def test_a_bias_at_zero_error_is_charged_beyond_the_deadzone(kind):
    """v6: run 18's integral net gave +0.34-0.38 V with e = 0 held from reset."""
    pr = P.probes(kind)
    assert pr.errors[0].tolist() == [0.0] * pr.errors.shape[1]
    ok = pr.targets.copy()
    for bias, charged in ((0.08, False), (0.35, True)):
        out = ok.copy()
        out[0] += bias
        assert bool(P.COSTS[kind](out[None], pr)[0] > 0.0) is charged, bias
    out = ok.copy()
    out[0] += 0.35
    assert P.COSTS[kind](out[None], pr)[0] == pytest.approx(0.35 - P.ZERO_SLACK_V)


@pytest.mark.parametrize("kind,hidden", [("pd", "lif"), ("i", "iwta")])
def test_batched_cost_equals_the_numpy_net_on_the_same_probes(kind, hidden):
    spec = NetSpec.for_net(kind, hidden, n=6)
    rng = np.random.default_rng(3)
    values = np.stack([spec.random(rng) for _ in range(3)])
    pr = P.probes(kind)
    ref = np.stack([
        np.stack([run(SNN(spec, spec.unflatten(v)), e) for e in pr.errors]) for v in values
    ])  # fmt: skip
    np.testing.assert_allclose(P.identity_cost(kind, spec, values), P.COSTS[kind](ref, pr),
                               atol=1e-12)  # fmt: skip


def test_i_cost_charges_a_flattening_output_that_stays_inside_the_band():
    """Level in the +-40 % band at every time, but the rise stalls: the slope term sees it."""
    pr = P.probes("i")
    t = P.DT * np.arange(1, pr.errors.shape[1] + 1)
    out = pr.targets * (1.4 - 0.8 * t / P.HOLD_S)  # 140 % at 0 s down to 60 % at 30 s
    out[P0:] = i_like()[0, P0:]  # the pulses integrate correctly
    first = round(P.I_FROM_S / P.BLOCK_S)
    blk, tgt = P._blocks(out)[1:P0, first:], P._blocks(pr.targets)[1:P0, first:]
    assert np.all(np.abs(blk - tgt) <= P.I_BAND * np.abs(tgt) + 1e-12)  # inside the band
    assert P.i_cost(out[None], pr)[0] > 0.02  # measured 0.049 V; the integrator: 0


def test_the_shipped_imitation_integrator_costs_far_less_than_a_negative_p():
    imit = ControllerFile.load("params/snn_i_iwta.json")  # measured 0.23 V
    pr = P.probes("i")
    assert P.identity_cost("i", imit.spec, imit.values[None])[0] < 0.3
    assert P.i_cost(-REFERENCE_GAINS.kp * pr.errors[None], pr)[0] > 1.0


def test_evolution_adds_exactly_the_weighted_identity_cost(tmp_path):
    from blimp_snn_core.training.evolve import ClosedLoopTrainer, EvolveConfig

    rng = np.random.default_rng(0)
    files = {}
    for kind, hidden in (("pd", "lif"), ("i", "iwta")):
        spec = NetSpec.for_net(kind, hidden, n=6)
        cf = ControllerFile(kind, spec, spec.random(rng))
        files[kind] = str(cf.save(tmp_path / f"{kind}.json"))
    base = EvolveConfig(mode="snn_full", pd_file=files["pd"], i_file=files["i"], generations=2,
                        popsize=6, blimps=2, flight_s=20.0, hold_s=(4.0, 8.0), test_flights=2,
                        imitation_weight=0.0, behaviour_weight=0.0)  # fmt: skip
    off = ClosedLoopTrainer(base, tmp_path / "off")
    on = ClosedLoopTrainer(dataclasses.replace(base, behaviour_weight=2.0), tmp_path / "on")
    genes = np.stack([on.searcher.m.numpy()] * 2)
    nets = on.nets(genes)
    extra = sum(P.identity_cost(k, *nets[k]) for k in ("pd", "i"))
    np.testing.assert_allclose(on.test_loss(genes), off.test_loss(genes) + 2.0 * extra, atol=1e-12)
    assert extra[0] > 0.0  # random nets are neither a PD nor an integrator


def test_pd_odd_cost_charges_a_lopsided_map_but_not_a_symmetric_one_of_any_gain():
    pr = P.probes("pd")
    for gain in (0.5, 1.0, 1.5):
        assert P.pd_odd_cost(gain * pr.targets[None], pr)[0] == 0.0
    held_neg = np.all(pr.errors < 0, axis=1)[:, None]  # the held -e rows (not the triangles)

    def scaled(neg: float) -> np.ndarray:
        return np.where(held_neg, neg, 1.0) * pr.targets

    # inside the free band: 20 % weaker on the negative side at every level
    assert P.pd_odd_cost(scaled(0.8)[None], pr)[0] == 0.0
    # run 58's shape: the negative side three times the positive one
    lop = scaled(3.0)
    assert P.pd_odd_cost(lop[None], pr)[0] > 0.3
    # a lopsided map that every other hinge accepts: only the odd term charges it
    assert P.pd_cost(lop[None], pr)[0] == 0.0
    assert P.pd_odd_cost(scaled(4.0)[None], pr)[0] > P.pd_odd_cost(lop[None], pr)[0]


def test_the_odd_term_enters_the_identity_cost_only_when_asked_and_only_for_pd():
    pd = ControllerFile.load("docs/training_runs/evolve_d6t_held_s58/snn_pd_lif.json")
    pr = P.probes("pd")
    plain = P.identity_cost("pd", pd.spec, pd.values[None])[0]
    odd = P.pd_odd_cost(P.simulate(pd.spec, pd.values[None], pr.errors).output, pr)[0]
    assert odd > 0.3  # run 58's PD net: -4.65 V at -1 m against +1.59 V at +1 m
    got = P.identity_cost("pd", pd.spec, pd.values[None], odd=2.0)[0]
    assert got == pytest.approx(plain + 2.0 * odd)
    i = ControllerFile.load("params/snn_full_i_rlif.json")
    assert P.identity_cost("i", i.spec, i.values[None], odd=2.0)[0] == \
        P.identity_cost("i", i.spec, i.values[None])[0]


def test_pd_odd_is_part_of_a_runs_identity_only_when_on(tmp_path):
    from blimp_snn_core.errors import ConfigError
    from blimp_snn_core.training.evolve import ClosedLoopTrainer, EvolveConfig

    rng = np.random.default_rng(1)
    files = {}
    for kind, hidden in (("pd", "lif"), ("i", "iwta")):
        spec = NetSpec.for_net(kind, hidden, n=6)
        files[kind] = str(ControllerFile(kind, spec, spec.random(rng)).save(
            tmp_path / f"{kind}.json"))
    base = EvolveConfig(mode="snn_full", pd_file=files["pd"], i_file=files["i"], generations=2,
                        popsize=6, blimps=2, flight_s=20.0, hold_s=(4.0, 8.0), test_flights=2)
    off = ClosedLoopTrainer(base, tmp_path / "off").identity()
    assert "pd_odd" not in off  # runs from before the term resume as they were
    on = ClosedLoopTrainer(dataclasses.replace(base, pd_odd=1.0), tmp_path / "on").identity()
    assert on["pd_odd"] == 1.0
    for bad in (-1.0, float("nan")):
        with pytest.raises(ConfigError, match="pd_odd"):
            dataclasses.replace(base, pd_odd=bad)
    with pytest.raises(ConfigError, match="pd_odd"):  # nothing to act inside
        dataclasses.replace(base, pd_odd=1.0, behaviour_weight=0.0)
