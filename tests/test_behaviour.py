"""Behaviour checks (blimp_snn_core.behaviour, `blimp-snn inspect`), validated on
controllers whose behaviour is known: the classic PD and integral pass, a latch, a
sign-flipped PD and a leaky integrator fail; spike counts on a hand-made net."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from blimp_snn_core import behaviour as bh
from blimp_snn_core.dataset import target_gains
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import PD, REFERENCE_GAINS, Integral
from blimp_snn_core.resources import params_dir
from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import NetSpec
from blimp_snn_ros.cli import main

KI, DT = REFERENCE_GAINS.ki, REFERENCE_GAINS.dt


class Latch:
    """Jumps to +-level once |e| exceeds a threshold and holds it: copies plateaus only."""

    def __init__(self, level: float, threshold: float = 0.05) -> None:
        self.level, self.threshold, self.y = level, threshold, 0.0

    def reset(self) -> None:
        self.y = 0.0

    def step(self, error: float) -> float:
        if abs(error) > self.threshold:
            self.y = math.copysign(self.level, error)
        return self.y


class Flipped:
    """A controller with its output sign reversed."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def reset(self) -> None:
        self.inner.reset()

    def step(self, error: float) -> float:
        return -self.inner.step(error)


class LeakyIntegrator:
    """y = a y + Ki T e with a = exp(-T / tau): forgets with time constant tau."""

    def __init__(self, tau_s: float) -> None:
        self.a, self.y = math.exp(-DT / tau_s), 0.0

    def reset(self) -> None:
        self.y = 0.0

    def step(self, error: float) -> float:
        self.y = self.a * self.y + KI * DT * error
        return self.y


def required_failures(report: bh.BehaviourReport) -> set[str]:
    return {c.name for c in report.checks if c.required and not c.passed}


@pytest.mark.parametrize("gains", [REFERENCE_GAINS, target_gains("pd")], ids=["d1", "d2"])
def test_classic_pd_passes_and_matches_its_target(gains):
    r = bh.inspect_controller(PD(gains), "pd")
    assert r.passed and all(c.passed for c in r.checks)
    assert r.held_output(0.3, 10.0) == pytest.approx(gains.kp * 0.3)
    assert r.held_output(-1.0, 30.0) == pytest.approx(-gains.kp)
    assert r.activity is None  # not a spiking net: the spike part is skipped
    assert r.pulse.output_v[-1] == pytest.approx(0.0)


def test_true_integrator_passes_and_keeps_its_level():
    r = bh.inspect_controller(Integral(), "i")
    assert r.passed and all(c.passed for c in r.checks)
    assert r.ramp.mae_v == pytest.approx(0.0, abs=1e-12)
    # Held e = 0.2 m: Ki e t (1 s mean ending at 30 s: t = 29.1 ... 30 s).
    assert r.held_output(0.2, 30.0) == pytest.approx(KI * 0.2 * 29.55)
    assert r.held_output(-1.0, 30.0) == pytest.approx(-REFERENCE_GAINS.i_clamp)  # clamped
    level = KI * 0.3 * 10.0
    assert r.pulse.output_v == pytest.approx([level] * len(r.pulse.after_s))


@pytest.mark.parametrize("level", [0.74, 1.2])
def test_a_latch_fails_as_integrator_even_at_the_right_magnitude(level):
    r = bh.inspect_controller(Latch(level), "i")
    assert not r.passed
    assert {"i_rising_e=+0.2", "i_rising_e=-0.2"} <= required_failures(r)
    if level == 0.74:  # the shipped IWTA net's level: half of Ki e t at 30 s
        assert "i_level_e=+0.2" in required_failures(r)
    else:  # 82 % of Ki e t: only "keeps rising" catches it
        assert r.check("i_level_e=+0.2").passed


def test_a_latch_as_pd_keeps_the_sign_but_is_flagged_for_not_decaying():
    r = bh.inspect_controller(Latch(0.5, threshold=0.02), "pd")
    assert r.passed  # the PD target is the sign only
    assert not r.check("pd_pulse_decays").passed


def test_sign_flipped_pd_fails_at_every_error():
    r = bh.inspect_controller(Flipped(PD()), "pd")
    assert required_failures(r) == {"pd_sign_10s", "pd_sign_30s"}
    assert "+1" in r.check("pd_sign_10s").detail and "-0.05" in r.check("pd_sign_10s").detail
    assert not r.check("pd_grows").passed


def test_pd_deadzone_below_the_sign_threshold_fails():
    class Deadzone(PD):
        def step(self, error: float) -> float:
            return super().step(error if abs(error) > 0.1 else 0.0)

    r = bh.inspect_controller(Deadzone(), "pd")
    assert "e = -0.1, -0.05, +0.05, +0.1 m" in r.check("pd_sign_10s").detail


def test_leaky_integrator_fails_and_a_nearly_ideal_one_passes():
    leaky = bh.inspect_controller(LeakyIntegrator(10.0), "i")
    assert {"i_level_e=+0.2", "i_level_e=-0.2"} <= required_failures(leaky)
    assert not leaky.check("i_pulse_keeps").passed
    assert bh.inspect_controller(LeakyIntegrator(1e4), "i").passed


def test_sign_flipped_integrator_fails():
    r = bh.inspect_controller(Flipped(Integral()), "i")
    assert required_failures(r) >= {"i_level_e=+0.2", "i_level_e=-0.2"}


class Lagged:
    """A controller whose output is its inner one's, ``n`` ticks late."""

    def __init__(self, inner, n: int) -> None:
        self.inner, self.n, self.q = inner, n, [0.0] * n

    def reset(self) -> None:
        self.inner.reset()
        self.q = [0.0] * self.n

    def step(self, error: float) -> float:
        self.q.append(self.inner.step(error))
        return self.q.pop(0)


def test_derivative_probe_reads_kd_from_a_pd_zero_from_a_p_and_the_lag_as_negative():
    g = target_gains("pd")
    for p in bh.derivative_map(PD(g), "pd"):
        assert p.kd_v_s_m == pytest.approx(g.kd, rel=1e-9)
        assert p.target_kd_v_s_m == pytest.approx(g.kd, rel=1e-9)
    p_only = PD(dataclasses.replace(g, kd=0.0))
    assert all(abs(p.kd_v_s_m) < 1e-9 for p in bh.derivative_map(p_only, "pd"))
    lag = bh.derivative_map(Lagged(p_only, 3), "pd")  # 0.3 s late: Kd_app = -Kp 0.3 s
    assert all(p.kd_v_s_m == pytest.approx(-g.kp * 0.3, rel=1e-6) for p in lag)
    r = bh.inspect_controller(p_only, "pd")
    assert r.passed and not r.check("pd_damps").passed  # advisory: the sign still holds
    half = bh.inspect_controller(PD(dataclasses.replace(g, kd=0.5 * g.kd)), "pd")
    assert half.check("pd_damps").passed


def test_pd_ramp_target_has_the_constant_derivative():
    r = bh.ramp_response(PD(target_gains("pd")), "pd")
    slope = 2.0 / (r.error_m.size - 1) / DT  # m/s
    mid = r.error_m.size // 2
    assert r.target_v[mid] == pytest.approx(
        REFERENCE_GAINS.kp * r.error_m[mid] + REFERENCE_GAINS.kd * slope
    )
    assert r.loss == pytest.approx(0.0, abs=1e-12)


# -- spikes and synaptic operations on hand-made nets ------------------------------------


def spiking_params(
    hidden: str, connectivity: str, n_hid: int, flip: bool = False
) -> tuple[NetSpec, dict[str, np.ndarray]]:
    """2 encoding neurons: neuron 0 spikes every tick for e = 1, every other at 0.05 m;
    neuron 1 the same for negative e.

    Hidden neuron 0 reads encoding 0, hidden 1 reads encoding 1 (weight 2); with threshold
    1 and no leak each spikes every other tick while its input spikes. The decoder gives
    +0.5 V per hidden-0 spike and -0.5 V per hidden-1 spike (no leak): the sign of e.
    """
    spec = NetSpec(hidden, connectivity, 2, n_hid)
    w = np.zeros((n_hid, 2))
    w[0, 0] = w[1, 1] = 2.0
    dec = np.zeros(n_hid)
    dec[:2] = [-0.5, 0.5] if flip else [0.5, -0.5]
    p = {
        "enc_w": np.array([2.0]),
        "enc_b": np.array([0.0]),
        "enc_tau_mem": np.zeros(2),
        "enc_theta": np.full(2, 0.09),  # e = 0.05 m: v = 0.1 > 0.09, then 0.01, 0.1, ...
        "hid_w": w if connectivity == "full" else np.array([[2.0, 0.0], [0.0, 2.0]]),
        "hid_tau_syn": np.zeros(n_hid),
        "hid_tau_mem": np.zeros(n_hid),
        "hid_theta": np.full(n_hid, 1.0),
        "dec_w": dec,
        "dec_tau_mem": np.array([0.0]),
    }
    if spec.recurrent:
        p["hid_w_rec"] = np.zeros((n_hid, n_hid))
    if spec.adaptive:
        p["hid_tau_th"] = np.zeros(n_hid)
        p["hid_w_th"] = np.zeros((n_hid, 2))
    return spec, p


def spiking_net(hidden: str, connectivity: str, n_hid: int, flip: bool = False) -> SNN:
    return SNN(*spiking_params(hidden, connectivity, n_hid, flip))


@pytest.mark.parametrize(
    ("hidden", "connectivity", "n_hid", "enc_fan", "hid_fan"),
    [
        ("lif", "pair", 2, 2, 1),  # W^h pair: 2 hidden neurons; decoder
        ("iwta", "pair", 2, 4, 1),  # + W^th to both hidden thresholds
        ("rlif", "pair", 2, 2, 3),  # hidden: + W^r to both hidden neurons
        ("riwta", "pair", 2, 4, 3),
        ("lif", "full", 4, 4, 1),  # W^h full: all 4 hidden neurons
        ("riwta", "full", 4, 8, 5),
    ],
)
def test_spikes_and_synops_per_tick_on_a_tiny_net(hidden, connectivity, n_hid, enc_fan, hid_fan):
    net = spiking_net(hidden, connectivity, n_hid)
    assert bh.fan_outs(net.spec) == {"encoding": enc_fan, "hidden": hid_fan}
    # 10 ticks each at +1, -1, 0 m: one encoding spike per tick in the first 20 ticks,
    # one hidden spike every other tick in them (5 + 5), nothing at 0.
    enc, hid = bh.spike_activity(net, (1.0, -1.0, 0.0), 1.0)
    assert (enc.layer, enc.neurons, hid.layer, hid.neurons) == ("encoding", 2, "hidden", n_hid)
    assert enc.spikes_per_tick == pytest.approx(20 / 30)
    assert hid.spikes_per_tick == pytest.approx(10 / 30)
    assert (enc.peak_spikes_per_tick, hid.peak_spikes_per_tick) == (1.0, 1.0)
    assert enc.synops_per_tick == pytest.approx(20 / 30 * enc_fan)
    assert hid.synops_per_tick == pytest.approx(10 / 30 * hid_fan)
    assert enc.rate == pytest.approx(20 / 30 / 2)


def test_report_of_a_spiking_net_has_activity_and_round_trips_to_json():
    r = bh.inspect_controller(spiking_net("lif", "pair", 2), "pd", source="tiny")
    assert r.passed  # it keeps the sign of e: the required PD checks hold
    d = json.loads(json.dumps(r.to_dict()))
    assert d["passed"] is True and d["kind"] == "pd"
    assert len(d["held"]) == len(bh.HELD_ERRORS_M) * len(bh.HELD_TIMES_S)
    assert [a["layer"] for a in d["activity"]] == ["encoding", "hidden"]
    assert len(d["ramp"]["output_v"]) == len(d["ramp"]["target_v"]) == 200
    assert "Result: PASS" in bh.format_report(r)


def test_unknown_kind_is_refused():
    with pytest.raises(bh.ConfigError, match="kind"):
        bh.inspect_controller(PD(), "pid")


# -- the command -----------------------------------------------------------------------


def save_net(path: Path, flip: bool = False) -> Path:
    spec, params = spiking_params("lif", "pair", 2, flip)
    return ControllerFile("pd", spec, spec.flatten(params)).save(path)


def test_inspect_exits_0_and_writes_json_and_plot(tmp_path, capsys):
    f = save_net(tmp_path / "net.json")
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    assert main(["inspect", str(f), "--json", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "Held error" in text and "synops/tick" in text and "Result: PASS" in text
    d = json.loads(out.read_text())
    assert d["passed"] is True and d["source"] == str(f)
    assert png.stat().st_size > 0


def test_inspect_exits_1_when_a_check_fails(tmp_path, capsys):
    f = save_net(tmp_path / "flipped.json", flip=True)
    assert main(["inspect", str(f)]) == 1
    assert "FAIL  pd_sign_10s" in capsys.readouterr().out


@pytest.mark.parametrize("content", [None, "{not json", '{"format": "x"}'])
def test_inspect_exits_2_naming_a_missing_or_malformed_file(tmp_path, capsys, content):
    f = tmp_path / "bad.json"
    if content is not None:
        f.write_text(content)
    assert main(["inspect", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(f) in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("name", sorted(p.name for p in params_dir().glob("snn_*.json")))
def test_the_report_runs_on_every_shipped_net(name):
    # Runs only: the shipped nets are known to fail and will be replaced (pins come later).
    r = bh.inspect_file(params_dir() / name)
    assert r.kind == ControllerFile.load(params_dir() / name).net
    assert r.activity is not None and all(a.synops_per_tick >= 0 for a in r.activity)
    assert all(np.isfinite(p.output_v) for p in r.held)
    assert isinstance(r.passed, bool)


def test_a_bias_at_zero_error_is_flagged_for_either_kind():
    class Biased:
        def __init__(self, inner, bias: float) -> None:
            self.inner, self.bias = inner, bias

        def reset(self) -> None:
            self.inner.reset()

        def step(self, error: float) -> float:
            return self.inner.step(error) + self.bias

    for inner, kind in ((PD(), "pd"), (Integral(), "i")):
        assert bh.inspect_controller(inner, kind).check("zero_at_rest").passed
        r = bh.inspect_controller(Biased(inner, 0.35), kind)
        assert not r.check("zero_at_rest").passed and "0.350" in r.check("zero_at_rest").detail
