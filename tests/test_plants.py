"""Plant models: double integrator, actuator state machine, blimp dynamics, lidar, params."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.plants import (
    BIAS_RANGE_V,
    Actuator,
    Blimp,
    DoubleIntegrator,
    Lidar,
    Plant,
    default_blimp_params,
    load_blimp_params,
)
from blimp_snn_core.plants.params import GRAVITY_MPS2, LidarParams

DT = 0.01


def actuator(**changes) -> Actuator:
    return Actuator(dataclasses.replace(default_blimp_params().actuator, **changes))


def quiet_blimp(buoyancy: str = "negative", instant_motor: bool = False, **dyn) -> Blimp:
    """The shipped blimp without sensor noise or air currents (optionally no motor lag)."""
    p = default_blimp_params(buoyancy)
    if instant_motor:
        p = dataclasses.replace(
            p, actuator=dataclasses.replace(p.actuator, motor_time_constant_s=0.0)
        )
    lidar = dataclasses.replace(p.lidar, noise_sigma_m=0.0, resolution_m=0.0)
    dynamics = dataclasses.replace(p.dynamics, air_current_sigma_n=0.0, **dyn)
    return Blimp(dataclasses.replace(p, lidar=lidar, dynamics=dynamics), seed=0)


def test_double_integrator_is_exact_for_constant_input():
    di = DoubleIntegrator(dt=0.1, gain=2.0, bias_v=0.3)
    di.reset(1.0)
    for _ in range(50):
        x = di.step(0.2)
    a, t = 2.0 * (0.2 + 0.3), 5.0
    assert x == pytest.approx(1.0 + 0.5 * a * t * t, rel=1e-12)
    assert di.v == pytest.approx(a * t, rel=1e-12)


def test_double_integrator_bias_is_the_papers_range_in_volts():
    assert BIAS_RANGE_V == pytest.approx(4 * 0.33)
    di = DoubleIntegrator()
    di.bias_v = -0.5
    di.reset(0.0)
    di.step(0.5)  # bias cancelled: stays at rest
    assert di.x == 0.0 and di.v == 0.0


def test_both_plants_offer_the_plant_interface():
    assert isinstance(DoubleIntegrator(), Plant)
    assert isinstance(Blimp(seed=0), Plant)


def test_commands_inside_the_deadzone_give_no_thrust_and_keep_the_servo():
    act = actuator()
    for u in (0.09, -0.09, 0.0):
        for _ in range(100):
            assert act.step(u, DT) == 0.0
    assert act.servo_angle_deg == 0.0 and act.target_direction == 1


def test_thrust_saturates_at_full_command():
    act = actuator(motor_time_constant_s=0.0)
    full = act.step(3.3, DT)
    assert act.step(10.0, DT) == pytest.approx(full)
    assert full == pytest.approx(default_blimp_params().actuator.thrust_max_n)


def test_motor_lag_is_first_order():
    tau = 0.2
    act = actuator(motor_time_constant_s=tau)
    for _ in range(20):  # 0.2 s = one time constant
        act.step(2.0, DT)
    assert act.motor_v == pytest.approx(2.0 * (1 - np.exp(-1.0)), rel=1e-9)


def test_reversal_gives_zero_thrust_for_the_reversal_time_then_resumes():
    t_rev = 0.5
    act = actuator(servo_reversal_time_s=t_rev, motor_time_constant_s=0.05)
    for _ in range(100):
        assert act.step(2.0, DT) > 0
    thrust = [act.step(-2.0, DT) for _ in range(100)]
    n_zero = round(t_rev / DT)
    assert all(f == 0.0 for f in thrust[: n_zero - 1])
    assert act.servo_angle_deg == 180.0
    before = act.step(-2.0, DT)
    assert all(f < 0 for f in thrust[n_zero:])
    assert before == pytest.approx(-actuator(motor_time_constant_s=0.0).step(2.0, DT), rel=1e-3)


def test_flip_back_mid_turn_reverses_from_where_the_servo_is():
    act = actuator(servo_reversal_time_s=1.0)
    act.step(1.0, DT)
    for _ in range(30):  # 0.3 s of a 1 s turn: 54 degrees
        act.step(-1.0, DT)
    assert act.servo_angle_deg == pytest.approx(54.0)
    back = [act.step(1.0, DT) for _ in range(30)]
    assert all(f == 0.0 for f in back[:29])  # 0.3 s back, not a full turn
    assert act.servo_angle_deg == 0.0 and act.step(1.0, DT) > 0


def test_deadzone_command_lets_a_started_turn_finish():
    act = actuator(servo_reversal_time_s=0.5)
    act.step(-1.0, DT)
    for _ in range(60):
        act.step(0.0, DT)
    assert act.servo_angle_deg == 180.0 and act.target_direction == -1


def test_blimp_hovers_when_thrust_balances_net_weight():
    b = quiet_blimp("negative", instant_motor=True)
    p = b.params.actuator
    weight = -b.params.dynamics.net_buoyancy_n
    u_hover = p.u_max_v * (weight / p.thrust_max_n) ** (1 / p.thrust_exponent)
    b.reset(1.0)
    for _ in range(300):
        b.step(u_hover)
    assert abs(b.v) < 1e-9
    assert b.true_altitude == pytest.approx(1.0, abs=1e-9)
    b.step(1.05 * u_hover)  # a little more thrust climbs
    assert b.v > 0


def test_blimp_reaches_terminal_velocity_under_constant_force():
    b = quiet_blimp("neutral", ceiling_m=None)
    b.disturbance_n = 0.02
    b.reset(0.0)
    for _ in range(1500):
        b.step(0.0)
    c1 = b.params.dynamics.drag_linear_n_per_mps
    c2 = b.params.dynamics.drag_quadratic_n_per_mps2
    v_term = (-c1 + np.sqrt(c1 * c1 + 4 * c2 * 0.02)) / (2 * c2)  # c1 v + c2 v^2 = F
    assert b.v == pytest.approx(v_term, rel=1e-3)


def test_negative_blimp_rests_on_the_floor_without_thrust():
    b = quiet_blimp("negative")
    b.reset(0.3)
    for _ in range(100):
        b.step(0.0)
    assert b.true_altitude == 0.0 and b.v == 0.0
    assert b.measured == pytest.approx(b.params.lidar.min_range_m)  # blind zone clips


def test_net_weight_is_grams_times_g():
    p = default_blimp_params("negative").dynamics
    assert p.net_buoyancy_n == pytest.approx(p.net_buoyancy_g * 1e-3 * GRAVITY_MPS2)
    assert p.net_buoyancy_n < 0
    assert default_blimp_params("neutral").dynamics.net_buoyancy_n == 0.0


def test_blimp_runs_are_reproducible_with_a_seed():
    runs = []
    for _ in range(2):
        b = Blimp(seed=7)
        b.reset(1.0)
        runs.append([b.step(1.0) for _ in range(100)])
    assert runs[0] == runs[1]
    b = Blimp(seed=8)
    b.reset(1.0)
    assert [b.step(1.0) for _ in range(100)] != runs[0]


def test_lidar_quantises_to_one_centimetre():
    lidar = Lidar(LidarParams(0.0, 0.01, 0.1, 12.0, 0), seed=0)
    assert lidar.measure(1.234) == pytest.approx(1.23)
    assert lidar.measure(0.05) == pytest.approx(0.1)
    assert lidar.measure(20.0) == pytest.approx(12.0)


def test_lidar_noise_has_the_configured_spread_and_a_seed_repeats_it():
    lidar = Lidar(LidarParams(0.02, 0.0, 0.1, 12.0, 0), seed=3)
    x = np.array([lidar.measure(5.0) for _ in range(20000)])
    assert x.mean() == pytest.approx(5.0, abs=0.001)
    assert x.std() == pytest.approx(0.02, rel=0.03)
    again = Lidar(LidarParams(0.02, 0.0, 0.1, 12.0, 0), seed=3)
    assert [again.measure(5.0) for _ in range(100)] == x[:100].tolist()


def test_lidar_delay_holds_readings_back_by_whole_samples():
    lidar = Lidar(LidarParams(0.0, 0.0, 0.1, 12.0, 2), seed=0)
    assert [lidar.measure(h) for h in (1.0, 2.0, 3.0, 4.0)] == [1.0, 1.0, 1.0, 2.0]


def test_shipped_blimp_file_loads_both_presets():
    assert load_blimp_params(buoyancy="neutral").buoyancy == "neutral"
    assert load_blimp_params().buoyancy == "negative"


@pytest.fixture
def blimp_yaml(tmp_path):
    from blimp_snn_core.resources import param_file

    text = param_file("blimp.yaml").read_text()
    f = tmp_path / "blimp.yaml"

    def write(old: str, new: str):
        assert old in text
        f.write_text(text.replace(old, new))
        return f

    return write


@pytest.mark.parametrize(
    ("old", "new", "field", "words"),
    [
        ("  mass_kg: 0.25", "", "dynamics.mass_kg", "missing"),
        ("thrust_max_n: 0.3", "thrust_max_n: strong", "actuator.thrust_max_n", "number"),
        ("noise_sigma_m: 0.01", "noise_sigma_m: -0.01", "lidar.noise_sigma_m", "outside"),
        ("mass_kg: 0.25", "mass_kg: 50", "dynamics.mass_kg", "outside"),
        ("delay_samples: 0", "delay_samples: 1.5", "lidar.delay_samples", "whole"),
        ("net_buoyancy_g: -5.0", "net_buoyancy_g: heavy", "dynamics.net_buoyancy_g", "number"),
        ("  floor_m: 0.0", "  floor_m: 0.0\n  flor_m: 0.0", "dynamics.flor_m", "unknown"),
        ("default: negative", "default: sinking", "buoyancy.default", "unknown preset"),
    ],
)
def test_bad_blimp_file_names_file_and_field(blimp_yaml, old, new, field, words):
    f = blimp_yaml(old, new)
    with pytest.raises(ConfigError) as info:
        load_blimp_params(f)
    assert info.value.field == field
    assert str(f) in str(info.value) and words in str(info.value)


def test_programmatic_variation_is_range_checked_too():
    p = default_blimp_params().dynamics
    with pytest.raises(ConfigError, match="mass_kg"):
        dataclasses.replace(p, mass_kg=-1.0)
