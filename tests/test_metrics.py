"""Step metrics on synthetic responses whose figures are known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from blimp_snn_core.metrics import (
    contact,
    format_table,
    schedule_figures,
    step_metrics,
    summarize,
)

DT = 0.1


def synthetic_run():
    """Hold 1.0 m for 20 s, step up to 1.5 m for 40 s, step down to 1.0 m for 40 s.

    Up step: a 0.25 m/s ramp (10 % = 1.05 m at 0.2 s, 90 % = 1.45 m at 1.8 s) to a
    1.6 m peak at 2.4 s, back at 0.04 m/s to 1.52 m and held: overshoot 0.10 m, inside
    +-5 cm from 3.65 s, steady-state error 0.02 m. Down step: first-order fall to 1.0 m.
    """
    t = np.arange(1000) * DT
    ref = np.where(t < 20, 1.0, np.where(t < 60, 1.5, 1.0))
    y = np.ones_like(t)
    up = (t >= 20) & (t < 60)
    tu = t[up] - 20
    # 0.25 m/s ramp from 1.0 to 1.6 (2.4 s), straight back to 1.52 by 4.4 s, then held
    y[up] = np.where(tu < 2.4, 1.0 + 0.25 * tu, np.maximum(1.52, 1.6 - 0.04 * (tu - 2.4)))
    down = t >= 60
    td = t[down] - 60
    # first-order fall from 1.52 toward 1.0 with tau 2 s, no overshoot, ends at 1.0
    y[down] = 1.0 + 0.52 * np.exp(-td / 2.0)
    u = np.where(up, 1.0, -0.5)
    return t, ref, y, u, np.array([0, 200, 600])


def test_known_rise_time_overshoot_and_steady_state_error():
    t, ref, y, u, b = synthetic_run()
    hold, up, _down = step_metrics(t, ref, y, u, b)
    assert hold.direction == "hold" and math.isnan(hold.overshoot_m)
    assert up.direction == "up"
    assert up.rise_time_s == pytest.approx(1.6, abs=DT)  # 0.05 m at 0.2 s -> 0.45 m at 1.8 s
    assert up.overshoot_m == pytest.approx(0.10, abs=1e-9)
    assert up.overshoot_frac == pytest.approx(0.20, abs=1e-9)
    assert up.ss_error_m == pytest.approx(0.02, abs=1e-9)
    assert up.ss_bias_m == pytest.approx(-0.02, abs=1e-9)
    assert up.oscillation_m == pytest.approx(0.0, abs=1e-9)
    assert up.settling_time_s == pytest.approx(3.65, abs=DT + 1e-9)
    assert up.effort_v == pytest.approx(1.0)


def test_monotone_step_has_no_overshoot_and_first_order_rise_time():
    t, ref, y, u, b = synthetic_run()
    down = step_metrics(t, ref, y, u, b)[2]
    assert down.direction == "down"
    assert down.start_m == 1.5 and down.target_m == 1.0
    assert down.overshoot_m == 0.0
    # y = 1 + 0.52 exp(-t/2) against the 0.5 m step from 1.5: 10 % at 1.45 m, 90 % at 1.05 m
    t10, t90 = 2 * math.log(0.52 / 0.45), 2 * math.log(0.52 / 0.05)
    assert down.rise_time_s == pytest.approx(t90 - t10, abs=DT + 1e-9)
    assert down.settling_time_s == pytest.approx(2 * math.log(0.52 / 0.05), abs=DT + 1e-9)


def test_oscillation_is_half_peak_to_peak_over_the_last_window():
    t = np.arange(600) * DT
    ref = np.full_like(t, 1.0)
    y = 1.0 + 0.06 * np.sin(2 * np.pi * t / 4.0)
    s = step_metrics(t, ref, y, np.zeros_like(t), np.array([0]))[0]
    assert s.oscillation_m == pytest.approx(0.06, rel=1e-3)
    assert s.ss_error_m == pytest.approx(0.06 * 2 / np.pi, rel=1e-2)


def test_never_settling_step_reports_nan():
    t = np.arange(300) * DT
    ref = np.where(t < 10, 0.5, 1.0)
    y = np.where(t < 10, 0.5, 0.8)  # stuck 20 cm short
    s = step_metrics(t, ref, y, np.zeros_like(t), np.array([0, 100]))[1]
    assert math.isnan(s.settling_time_s) and math.isnan(s.rise_time_s)
    assert s.ss_error_m == pytest.approx(0.2)


def test_summary_separates_up_and_down_steps_and_table_lists_them():
    t, ref, y, u, b = synthetic_run()
    steps = step_metrics(t, ref, y, u, b)
    summary = summarize(steps)
    assert summary["up"]["n"] == 1 and summary["down"]["n"] == 1 and summary["steps"]["n"] == 2
    assert summary["up"]["overshoot_m"] == pytest.approx(0.10)
    assert summary["steps"]["overshoot_m"] == pytest.approx(0.05)
    table = format_table(steps)
    assert "10.0 (20%)" in table
    assert table.count("\n") == 2 + len(steps) + 1 + len(summary) - 1


def test_schedule_figures_take_the_mean_and_worst_hold_and_overshoot_per_direction():
    t, ref, y, u, b = synthetic_run()
    steps = step_metrics(t, ref, y, u, b)
    figs = schedule_figures(steps)
    ss = [s.ss_error_m for s in steps]
    assert figs["ss_error_m"] == pytest.approx(np.mean(ss))
    assert figs["ss_error_worst_m"] == pytest.approx(0.02)
    assert figs["overshoot_up_m"] == pytest.approx(0.10)
    assert figs["overshoot_down_m"] == pytest.approx(0.0)
    assert figs["max_overshoot_m"] == pytest.approx(0.10)
    assert figs["unsettled_steps"] == 0
    assert figs["settling_worst_s"] == max(steps[1].settling_time_s, steps[2].settling_time_s)


def test_contact_counts_ticks_at_a_limit_after_take_off_only():
    h = np.array([0.0, 0.0, 0.2, 0.5, 0.0, 0.0, 0.3, 3.0, 3.0, 2.9])
    c = contact(h, 0.0, 3.0)
    assert (c.takeoff_index, c.floor_ticks, c.ceiling_ticks) == (2, 2, 2)
    assert c.first_contact_index == 4 and c.touched and c.ticks == 4
    clean = contact(np.array([0.0, 0.1, 0.5, 1.0]), 0.0, None)
    assert not clean.touched and clean.first_contact_index == -1
    grounded = contact(np.zeros(5), 0.0, 3.0)  # never took off: all of it on the floor
    assert grounded.takeoff_index == -1 and grounded.floor_ticks == 5


def test_a_touch_between_ticks_is_contact():
    """The plant stops at a limit and may leave it again within the 0.1 s period: ticks
    alone missed such touches (the PID at +1 g touched in 5 of 5 seeds, counted in 1)."""
    h = np.array([0.0, 0.05, 0.2, 0.004, 0.3, 2.95, 1.0])
    limit = np.array([0, -1, 0, -1, 0, 1, 0])  # (the period that ended at each tick)
    assert not contact(h, 0.0, 3.0).touched
    c = contact(h, 0.0, 3.0, limit=limit)
    assert (c.takeoff_index, c.floor_ticks, c.ceiling_ticks, c.first_contact_index) == (1, 1, 1, 3)


def test_the_plant_flags_a_period_that_touched_a_limit_between_ticks():
    from blimp_snn_core.plants import Blimp

    b = Blimp(dt=0.1, seed=0)
    b.reset(0.5)
    assert b.limit == 0 and b.state["limit"] == 0.0
    b.h, b.v = 0.004, -0.2  # falling onto the floor, full thrust up: touch, then lift off
    for _ in range(3):
        b.step(3.3)
    b.h, b.v = 0.004, -0.2
    b.step(3.3)
    assert b.limit == -1 and b.true_altitude > 0.0  # touched, and off it again by the tick
    b.step(3.3)
    assert b.limit == 0
    b.h, b.v = b.params.dynamics.ceiling_m - 0.002, 0.3
    b.step(-3.3)
    assert b.limit == 1


def test_a_millimetre_lift_is_not_take_off_but_a_bounce_from_above_it_is_contact():
    creep = np.array([0.0, 0.0, 0.002, 0.0, 0.01, 0.05, 0.3, 0.5])  # thrust building
    c = contact(creep, 0.0, 3.0)
    assert c.takeoff_index == 5 and not c.touched
    bounce = np.array([0.0, 0.019, 0.1, 0.0, 0.0, 0.2, 0.5])  # a hop back onto the floor
    b = contact(bounce, 0.0, 3.0)
    assert (b.takeoff_index, b.floor_ticks, b.first_contact_index) == (1, 2, 3)
    never = contact(np.array([0.0, 0.005, 0.0, 0.008, 0.0]), 0.0, 3.0)  # never cleared 1 cm
    assert never.takeoff_index == -1 and never.floor_ticks == 5


def test_a_nan_altitude_makes_the_overshoot_unknown_not_zero():
    """``max(0.0, nan)`` is 0.0: a NaN in the step read as no overshoot (and passed an
    overshoot check); it is NaN, which the table prints as unknown."""
    t, ref, y, u, b = synthetic_run()
    y = y.copy()
    y[230] = np.nan  # (inside the up step)
    up = step_metrics(t, ref, y, u, b)[1]
    assert math.isnan(up.overshoot_m)
