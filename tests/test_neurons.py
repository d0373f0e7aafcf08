"""Paper eqs. (1)-(3) against values worked out by hand on a 2 + 2 network."""

from __future__ import annotations

import numpy as np
import pytest

from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import NetSpec, dense

ERRORS = [1.0, 1.0, 1.0, -1.0]


def tiny(hidden: str) -> tuple[NetSpec, dict[str, np.ndarray]]:
    spec = NetSpec(hidden, "pair", 2, 2)
    p = {
        "enc_w": np.array([1.0]),  # pair: neuron 0 gets +1, neuron 1 gets -1
        "enc_b": np.array([0.5]),  # shared by the pair
        "enc_tau_mem": np.array([0.5, 0.5]),
        "enc_theta": np.array([1.0, 1.0]),
        "hid_w": np.array([[1.0, 0.0], [0.0, 1.0]]),  # hidden 0 <- enc 0, hidden 1 <- enc 1
        "hid_tau_syn": np.array([0.5, 0.5]),
        "hid_tau_mem": np.array([0.5, 0.5]),
        "hid_theta": np.array([1.2, 1.2]),
        "dec_w": np.array([0.5, -0.25]),
        "dec_tau_mem": np.array([0.5]),
    }
    if spec.recurrent:
        p["hid_w_rec"] = np.array([[0.0, 0.5], [0.3, 0.0]])
    if spec.adaptive:
        p["hid_tau_th"] = np.array([0.5, 0.5])
        p["hid_w_th"] = np.array([[0.4, 0.0], [0.0, 0.4]])
    return spec, p


def run(hidden: str):
    spec, p = tiny(hidden)
    net = SNN(spec, p)
    out, enc, hid, v_enc = [], [], [], []
    for e in ERRORS:
        out.append(net.step(e))
        enc.append(net.s_enc.copy())
        hid.append(net.s_hid.copy())
        v_enc.append(net.v_enc.copy())
    return net, np.array(out), np.array(enc), np.array(hid), np.array(v_enc)


def test_encoding_pair_shares_bias_and_flips_weight():
    spec, p = tiny("lif")
    d = dense(spec, p)
    assert d["enc_w"].tolist() == [1.0, -1.0]
    assert d["enc_b"].tolist() == [0.5, 0.5]


def test_encoding_layer_follows_lif_with_soft_reset_and_zero_synaptic_decay():
    # i = w e + b; v_t = 0.5 v_{t-1} + i - s_{t-1} * 1.0; s = v > 1
    _, _, enc, _, v = run("lif")
    assert v[:, 0] == pytest.approx([1.5, 1.25, 1.125, -0.9375])
    assert v[:, 1] == pytest.approx([-0.5, -0.75, -0.875, 1.0625])
    assert enc.tolist() == [[1, 0], [1, 0], [1, 0], [0, 1]]


def test_lif_hidden_layer_and_leaky_integrator_decoder():
    # hidden 0: i = [1, 1.5, 1.75], v = [1, 2.0, 1.55 (= 0.5*2 - 1.2 + 1.75)] vs theta 1.2
    # decoder: y = 0.5 y + 0.5 s0 - 0.25 s1
    net, out, _, hid, _ = run("lif")
    assert hid.tolist() == [[0, 0], [1, 0], [1, 0], [0, 0]]
    assert out == pytest.approx([0.0, 0.5, 0.75, 0.375])
    assert net.v_hid == pytest.approx([0.45, 1.0])


def test_iwta_threshold_moves_with_input_spikes_and_decays_to_base():
    # th_t = 1.2 + 0.5 (th_{t-1} - 1.2) + 0.4 s_enc: [1.6, 1.8, 1.9, 1.55] for neuron 0;
    # the soft reset at t=2 subtracts the crossed threshold 1.8: v = 1.0 - 1.8 + 1.75.
    net, out, _, hid, _ = run("iwta")
    assert hid.tolist() == [[0, 0], [1, 0], [0, 0], [0, 0]]
    assert out == pytest.approx([0.0, 0.5, 0.25, 0.125])
    assert net.th_hid == pytest.approx([1.55, 1.6])
    assert net.v_hid[0] == pytest.approx(0.5 * 0.95 + 0.875)


def test_recurrent_input_is_previous_tick_hidden_spikes():
    # hidden 1 gets 0.3 from hidden 0's spikes at t=1 and t=2: i = [0.3, 0.15 + 0.3 + 1]
    net, out, _, hid, _ = run("rlif")
    assert hid.tolist() == [[0, 0], [1, 0], [1, 0], [0, 1]]
    assert out == pytest.approx([0.0, 0.5, 0.75, 0.125])
    assert net.i_hid == pytest.approx([0.875, 1.45])


def test_riwta_combines_recurrence_and_threshold_adaptation():
    net, out, _, hid, _ = run("riwta")
    # hidden 0 spikes only at t=1 (as in IWTA), so hidden 1 gets 0.3 at t=2 only:
    # i1 = [0, 0, 0.3, 0.15 + 1], v1 = [0, 0, 0.3, 0.15 + 1.15] below th1 = 1.6.
    assert hid.tolist() == [[0, 0], [1, 0], [0, 0], [0, 0]]
    assert out == pytest.approx([0.0, 0.5, 0.25, 0.125])
    assert net.i_hid[1] == pytest.approx(1.15)
    assert net.v_hid[1] == pytest.approx(1.3)


def test_spike_needs_potential_strictly_above_threshold():
    spec, p = tiny("lif")
    p["enc_w"][:] = 0.0
    p["enc_b"][:] = 1.0  # v = 1.0 = theta exactly at the first step: H(0) = 0
    p["enc_tau_mem"][:] = 0.0
    net = SNN(spec, p)
    net.step(0.0)
    assert net.s_enc.tolist() == [0.0, 0.0]


def test_reset_restores_initial_state():
    spec, p = tiny("riwta")
    net = SNN(spec, p)
    first = [net.step(e) for e in ERRORS]
    net.reset()
    assert [net.step(e) for e in ERRORS] == first


def test_adaptive_threshold_is_clamped_at_the_floor_and_base_bounds_start_there():
    """W^th pulls the threshold down on every input spike; it stops at theta_floor."""
    from blimp_snn_core.spec import THETA_FLOOR

    spec, p = tiny("iwta")
    assert spec.block("hid_theta").low == THETA_FLOOR == spec.block("enc_theta").low
    p["hid_w_th"] = np.array([[-1.0, 0.0], [0.0, -1.0]])
    p["hid_tau_th"] = np.array([0.9, 0.9])
    net = SNN(spec, p)
    lowest = []
    for _ in range(50):
        net.step(1.0)
        lowest.append(net.th_hid.min())
    assert min(lowest) == THETA_FLOOR  # reached, never passed
    unclamped = SNN(NetSpec("iwta", "pair", 2, 2, theta_floor=None), p)
    low2 = []
    for _ in range(50):
        unclamped.step(1.0)
        low2.append(unclamped.th_hid.min())
    assert min(low2) < 0


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_population_backends_apply_the_same_clamp(backend):
    from blimp_snn_core.population import simulate

    spec = NetSpec("riwta", "pair", 8, 8)
    rng = np.random.default_rng(5)
    values = spec.random(rng, 6)
    p = spec.unflatten(values)
    p["hid_w_th"][:] = -np.abs(p["hid_w_th"])  # thresholds driven to the floor
    values = spec.flatten(p)
    errors = rng.normal(0, 0.5, (2, 200))
    out = simulate(spec, values, errors, backend=backend).output
    for i in range(6):
        net = SNN(spec, spec.unflatten(values[i]))
        for b in range(2):
            net.reset()
            ref = [net.step(x) for x in errors[b]]
            np.testing.assert_allclose(out[i, b], ref, rtol=0, atol=1e-9)

def test_an_iwta_net_without_threshold_weights_skips_the_update_with_the_same_spikes():
    """W^th = 0: the threshold stays at its base exactly, so SNN drops the update: the same
    spikes as the compiled simulator (which keeps it), and outputs within the rounding of
    the decoder's sum (numpy's ``dot`` sums in the order the CPU's BLAS kernel picks: 43 of
    600 outputs 4e-16 V apart on an AMD EPYC, none on the AVX-512 machine before)."""
    from blimp_snn_core.population import simulate
    from blimp_snn_core.training.design import designed_i

    cf = designed_i(limit=False)  # the IWTA-LIF design: W^th = 0
    assert cf.spec.hidden == "iwta"
    p = cf.spec.unflatten(cf.values.copy())
    p["hid_tau_th"][:] = np.linspace(0.0, 1.0, p["hid_tau_th"].size)  # irrelevant without W^th
    values = cf.spec.flatten(p)
    net = SNN(cf.spec, cf.spec.unflatten(values))
    assert net.w_th is None and net.tau_th is None
    rng = np.random.default_rng(3)
    e = np.repeat(rng.uniform(-1, 1, 30), 20)
    u, spikes = [], []
    for x in e:
        u.append(net.step(x))
        spikes.append(net.s_hid > 0)
    ref = simulate(cf.spec, values[None], e[None], record=True)
    np.testing.assert_array_equal(np.array(spikes), ref.hid_spikes[0, 0])
    np.testing.assert_allclose(u, ref.output[0, 0], rtol=0, atol=1e-12)
    p["hid_w_th"][3, 5] = 0.01  # one weight: adaptive again
    assert SNN(cf.spec, p).w_th is not None
