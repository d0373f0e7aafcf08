"""Closed-loop fitness: seeded randomised flights, and a cost that ranks controllers sensibly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("numba")

from blimp_snn_core.plants.params import default_blimp_params
from blimp_snn_core.population.flight import fly
from blimp_snn_core.spec import NetSpec
from blimp_snn_core.training.fitness import (
    BlimpRanges,
    FitnessWeights,
    cost_terms,
    evaluate,
    fitness,
    sample_blimps,
    sample_flights,
    sample_schedule,
)


@pytest.fixture(scope="module")
def flights():
    return sample_flights((3, 0), 6, 60.0)


def test_flights_are_reproducible_from_their_seed(flights):
    again = sample_flights((3, 0), 6, 60.0)
    for name in ("reference", "plant", "plant_int", "force_n", "air_noise", "lidar_noise"):
        np.testing.assert_array_equal(getattr(again, name), getattr(flights, name))
    other = sample_flights((3, 1), 6, 60.0)
    assert not np.array_equal(other.reference, flights.reference)
    assert flights.reference.shape == (6, 600)


def test_sampled_blimps_stay_in_their_ranges():
    base = default_blimp_params()
    r = BlimpRanges()
    blimps = sample_blimps(np.random.default_rng(0), 200)
    d0 = base.dynamics
    buoy = [b.dynamics.net_buoyancy_g for b in blimps]
    mass = [b.dynamics.mass_kg / d0.mass_kg for b in blimps]
    added = [b.dynamics.added_mass_kg / d0.added_mass_kg for b in blimps]
    drag = [b.dynamics.drag_quadratic_n_per_mps2 / d0.drag_quadratic_n_per_mps2 for b in blimps]
    servo = [b.actuator.servo_reversal_time_s for b in blimps]
    noise = [b.lidar.noise_sigma_m for b in blimps]
    delay = {b.lidar.delay_samples for b in blimps}
    air = [b.dynamics.air_current_sigma_n / d0.air_current_sigma_n for b in blimps]
    for vals, (lo, hi) in (
        (buoy, r.buoyancy_g), (mass, r.mass_scale), (drag, r.drag_scale),
        (servo, r.servo_reversal_s), (noise, r.lidar_noise_m), (air, r.air_scale),
    ):  # fmt: skip
        assert lo <= min(vals) and max(vals) <= hi
        assert max(vals) - min(vals) > 0.8 * (hi - lo)  # spread over the range
    np.testing.assert_allclose(mass, added)  # mass and added mass scale together
    assert delay == {base.lidar.delay_samples, base.lidar.delay_samples + 1}
    # the unseen validation variants are not sampled
    assert {b.actuator.thrust_exponent for b in blimps} == {base.actuator.thrust_exponent}
    assert {b.actuator.motor_time_constant_s for b in blimps} == {
        base.actuator.motor_time_constant_s
    }


def test_schedules_step_both_ways_within_bounds():
    rng = np.random.default_rng(1)
    for _ in range(50):
        s = sample_schedule(rng, 120.0)
        assert s.n == 1200
        steps = np.diff(s.levels)
        assert steps.size >= 3
        assert np.all((np.abs(steps) >= 0.3 - 1e-12) & (np.abs(steps) <= 1.0 + 1e-12))
        assert (steps > 0).any() and (steps < 0).any()
        assert s.levels.min() >= 0.4 and s.levels.max() <= 1.8


def test_cost_terms_follow_the_recorded_flight(flights):
    res = fly("pid", flights)
    only = FitnessWeights(
        tracking=1.0, steady=0.0, overshoot=0.0, chatter=0.0, contact=0.0, touched=0.0
    )
    t = cost_terms(res, flights, only)
    want = np.abs(flights.reference - res.altitude[0]).mean(axis=1)
    np.testing.assert_allclose(t["cost"][0], want, rtol=1e-12)
    chat = cost_terms(res, flights, replace(only, tracking=0.0, chatter=1.0))["cost"][0]
    np.testing.assert_allclose(chat, np.abs(np.diff(res.command[0], axis=1)).mean(axis=1))
    w = FitnessWeights()
    cost = cost_terms(res, flights, w)["cost"]
    np.testing.assert_allclose(
        fitness(res, flights, w), 0.75 * cost.mean(axis=1) + 0.25 * cost.max(axis=1)
    )
    np.testing.assert_allclose(evaluate("pid", flights), fitness(res, flights))


def test_fitness_ranks_pid_above_pd_above_a_silent_net(flights):
    spec = NetSpec.for_net("pd", "lif")
    silent = spec.unflatten(spec.random(np.random.default_rng(0), 1))
    silent["dec_w"][:] = 0.0  # never commands anything: the heavy blimps sink to the floor
    f_silent = evaluate("snn_pd", flights, pd=(spec, spec.flatten(silent)))
    f_pid, f_pd = evaluate("pid", flights), evaluate("pd", flights)
    assert f_pid[0] < f_pd[0] < f_silent[0]
    res = fly("snn_pd", flights, pd=(spec, spec.flatten(silent)), record=False)
    terms = cost_terms(res, flights)
    assert terms["contact"].max() >= FitnessWeights().touched  # a touch costs at least 0.5 m


def test_takeoff_starts_that_fraction_of_flights_on_the_floor_and_changes_nothing_else():
    from blimp_snn_core.population.flight import PLANT_FIELDS

    a = sample_flights((3, 1), 8, 60.0)
    b = sample_flights((3, 1), 8, 60.0, takeoff=0.5)
    h0 = PLANT_FIELDS.index("h0")
    assert np.array_equal(a.reference, b.reference)
    assert np.array_equal(np.delete(a.plant, h0, axis=1), np.delete(b.plant, h0, axis=1))
    assert np.array_equal(a.plant[:, h0], a.reference[:, 0])  # in the air at the setpoint
    on_floor = b.plant[:, h0] == 0.0
    assert on_floor.sum() == 4 and np.array_equal(b.plant[~on_floor, h0], b.reference[~on_floor, 0])


def test_held_flights_start_on_the_floor_pushed_down_then_let_go_and_change_nothing_else():
    from blimp_snn_core.population.flight import PLANT_FIELDS
    from blimp_snn_core.training.fitness import GRAM_FORCE_N, HELD_G

    a = sample_flights((3, 1), 8, 180.0, takeoff=0.5)
    b = sample_flights((3, 1), 8, 180.0, takeoff=0.5, held=0.25)
    h0 = PLANT_FIELDS.index("h0")
    assert np.array_equal(a.reference, b.reference)
    assert np.array_equal(np.delete(a.plant, h0, axis=1), np.delete(b.plant, h0, axis=1))
    assert np.array_equal(a.air_noise, b.air_noise) and np.array_equal(a.lidar_noise, b.lidar_noise)
    pushed = (b.force_n < a.force_n - 1e-12).any(axis=1)
    assert pushed.sum() == 2  # ceil(0.25 * 8)
    assert np.all(b.plant[pushed, h0] == 0.0)  # on the floor
    assert np.array_equal(b.force_n[~pushed], a.force_n[~pushed])
    for r in np.flatnonzero(pushed):
        held_ticks = np.flatnonzero(b.force_n[r] < a.force_n[r] - 1e-12)
        assert held_ticks[0] == 0 and np.all(np.diff(held_ticks) == 1)  # from t = 0, one span
        assert 400 <= held_ticks.size <= 1200  # 40-120 s
        assert np.allclose(a.force_n[r, held_ticks] - b.force_n[r, held_ticks],
                           HELD_G * GRAM_FORCE_N)  # fmt: skip
        after = held_ticks[-1] + 1
        assert np.array_equal(b.force_n[r, after:], a.force_n[r, after:])
    with pytest.raises(ValueError, match="held_range_s"):
        sample_flights((3, 1), 8, 100.0, held=0.25)  # holds up to 120 s do not fit


def test_a_held_flight_sits_on_the_floor_while_held_and_climbs_once_let_go():
    from blimp_snn_core.population.flight import fly as fly_batch

    f = sample_flights((5, 2), 4, 180.0, held=1.0)
    res = fly_batch("pid", f, record=True)
    pushed_until = [int(np.flatnonzero(row < row[-1] - 1e-12)[-1]) for row in f.force_n]
    for r, end in enumerate(pushed_until):
        h = res.altitude[0, r]
        assert h[: end - 5].max() < 0.02  # held: more than the rotors lift
        assert h[end + 1 :].max() > 0.3  # let go: the PID takes it up
