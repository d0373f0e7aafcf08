"""The reference PID: eq. (4), its limits, the vectorised targets and the gain file."""

from __future__ import annotations

import numpy as np
import pytest

from blimp_snn_core.control import Controller
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.pid import (
    PD,
    PID,
    REFERENCE_GAINS,
    Integral,
    PIDGains,
    load_pid_gains,
    pid_terms,
)

GAINS = PIDGains(kp=2.0, ki=0.5, kd=0.3, dt=0.1, i_clamp=10.0, u_max=100.0)
ERRORS = [0.5, 0.3, -0.1, 0.2]


def test_eq4_matches_hand_computed_values():
    # p = 2 e; i = 0.5 * 0.1 * cumsum(e); d = 0.3 (e_k - e_{k-1}) / 0.1 with e_{-1} = e_0
    expected = [
        (1.00, 0.025, 0.0),
        (0.60, 0.040, -0.6),
        (-0.20, 0.035, -1.2),
        (0.40, 0.045, 0.9),
    ]
    c = PID(GAINS)
    for e, (p, i, d) in zip(ERRORS, expected, strict=True):
        u = c.step(e)
        assert c.terms == pytest.approx({"p": p, "i": i, "d": d})
        assert u == pytest.approx(p + i + d)


def test_first_sample_has_no_derivative_kick():
    c = PID(REFERENCE_GAINS)
    c.step(0.5)
    assert c.terms["d"] == 0.0


def test_reset_forgets_integral_and_past_error():
    c = PID(GAINS)
    for e in ERRORS:
        c.step(e)
    c.reset()
    c.step(0.5)
    assert c.terms == pytest.approx({"p": 1.0, "i": 0.025, "d": 0.0})


def test_integral_term_is_clamped_and_unwinds_from_the_clamp():
    g = PIDGains(kp=0.0, ki=1.0, kd=0.0, dt=0.1, i_clamp=0.25, u_max=10.0)
    c = Integral(g)
    for _ in range(10):  # would reach 1.0 unclamped
        c.step(1.0)
    assert c.terms["i"] == pytest.approx(0.25)
    c.step(-1.0)  # anti-windup: one step back from the clamp, not from 1.0
    assert c.terms["i"] == pytest.approx(0.15)


def test_output_saturates_but_terms_keep_the_unsaturated_sum():
    c = PID(REFERENCE_GAINS)
    c.step(0.0)
    u = c.step(2.0)  # p = 5.94 V, d = 92.4 V
    assert u == pytest.approx(3.3)
    assert sum(c.terms.values()) > 90.0
    assert c.step(-5.0) == pytest.approx(-3.3)


def test_terms_sum_to_the_command_below_saturation():
    rng = np.random.default_rng(1)
    c = PID(REFERENCE_GAINS)
    for e in rng.normal(0.0, 0.01, 50):
        u = c.step(e)
        if abs(u) < REFERENCE_GAINS.u_max:
            assert u == pytest.approx(sum(c.terms.values()), abs=1e-12)


def test_pd_and_integral_variants_split_the_pid():
    rng = np.random.default_rng(2)
    full, pd, i = PID(GAINS), PD(GAINS), Integral(GAINS)
    for e in rng.normal(0.0, 0.3, 30):
        u_full, u_pd, u_i = full.step(e), pd.step(e), i.step(e)
        assert set(pd.terms) == {"p", "d"} and set(i.terms) == {"i"}
        assert u_full == pytest.approx(u_pd + u_i, abs=1e-12)


def test_controllers_satisfy_the_protocol():
    for c in (PID(), PD(), Integral()):
        assert isinstance(c, Controller)
        assert c.dt == pytest.approx(0.1)


def test_reference_gains_convert_motor_units_to_volts():
    assert REFERENCE_GAINS.kp == pytest.approx(2.97)
    assert REFERENCE_GAINS.ki == pytest.approx(0.2475)
    assert REFERENCE_GAINS.kd == pytest.approx(4.62)
    assert REFERENCE_GAINS.i_clamp == pytest.approx(3.3)
    assert REFERENCE_GAINS.in_motor_units()["kd"] == pytest.approx(14.0)


def test_two_sample_derivative_averages_the_last_two_differences():
    g = PIDGains(kp=0.0, ki=0.0, kd=1.0, dt=0.1, derivative_window=2)
    c = PID(g, use_p=False, use_i=False)
    out = [(c.step(e), c.terms["d"])[1] for e in [0.0, 0.2, 0.6, 0.6]]
    # (e_k - e_{k-2}) / 0.2, with e_{-1} = e_{-2} = e_0
    assert out == pytest.approx([0.0, 1.0, 3.0, 2.0])


@pytest.mark.parametrize("window", [1, 2])
def test_pid_terms_equals_stepping_the_controller(window):
    g = PIDGains.from_motor_units(i_clamp=2.0, derivative_window=window)  # clamp will act
    e = np.concatenate([np.full(60, 0.8), np.random.default_rng(3).normal(0, 0.2, 140)])
    vec = pid_terms(e, g)
    c = PID(g)
    stepped = {k: [] for k in ("p", "i", "d", "u")}
    for x in e:
        stepped["u"].append(c.step(x))
        for k, v in c.terms.items():
            stepped[k].append(v)
    assert np.max(np.abs(vec["i"])) == pytest.approx(g.i_clamp)
    for k in stepped:
        np.testing.assert_allclose(vec[k], stepped[k], rtol=0, atol=1e-12)


def test_pid_terms_returns_only_the_enabled_parts():
    out = pid_terms(np.array([0.1, 0.2]), GAINS, use_i=False)
    assert set(out) == {"p", "d", "u"}
    np.testing.assert_allclose(out["u"], out["p"] + out["d"])


def test_shipped_pid_file_holds_the_reference_gains():
    assert load_pid_gains() == REFERENCE_GAINS


GOOD = (
    "units: motor\nkp: 9\nki: 0.75\nkd: 14\ndt_s: 0.1\ni_clamp: 10\nu_max: 10\n"
    "derivative_window: 1\n"
)


def test_pid_file_in_volts_is_not_converted(tmp_path):
    f = tmp_path / "pid.yaml"
    f.write_text(GOOD.replace("units: motor", "units: volts"))
    assert load_pid_gains(f).kp == pytest.approx(9.0)


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [
        (("kd: 14\n", ""), "kd", "missing"),
        (("ki: 0.75", "ki: fast"), "ki", "number"),
        (("kp: 9", "kp: -1"), "kp", ">= 0"),
        (("units: motor", "units: furlongs"), "units", "motor"),
        (("dt_s: 0.1", "dt_s: 0"), "dt_s", "> 0"),
        (("u_max: 10\n", "u_max: 10\nkpp: 1\n"), "kpp", "unknown"),
    ],
)
def test_bad_pid_file_names_file_and_field(tmp_path, edit, field, words):
    f = tmp_path / "pid.yaml"
    f.write_text(GOOD.replace(*edit))
    with pytest.raises(ConfigError) as info:
        load_pid_gains(f)
    assert info.value.field == field
    assert str(f) in str(info.value) and words in str(info.value)


def test_unreadable_pid_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_pid_gains(tmp_path / "absent.yaml")
