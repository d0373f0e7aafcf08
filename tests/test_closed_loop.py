"""Closed loop: the reference controllers on the calibrated blimp land in the paper's band."""

from __future__ import annotations

import time

import numpy as np
import pytest

from blimp_snn_core.closed_loop import run_closed_loop
from blimp_snn_core.metrics import result_metrics, summarize
from blimp_snn_core.pid import PD, PID
from blimp_snn_core.plants import Blimp, DoubleIntegrator, default_blimp_params
from blimp_snn_core.schedule import random_schedule, step_schedule

SEEDS = range(5)


def pid_runs():
    return [run_closed_loop(PID(), Blimp(seed=s), step_schedule()) for s in SEEDS]


@pytest.fixture(scope="module")
def negative_pid():
    return [result_metrics(r) for r in pid_runs()]


def test_pid_reaches_and_holds_every_setpoint_on_the_negative_blimp(negative_pid):
    for steps in negative_pid:
        for s in steps:
            assert s.ss_error_m < 0.05, s  # mean |e| over the last 10 s of each step
            assert abs(s.ss_bias_m) < 0.05, s  # the integral removes the weight's offset


def test_pid_overshoot_lands_in_the_calibrated_band(negative_pid):
    up = np.mean([summarize(m)["up"]["overshoot_m"] for m in negative_pid])
    down = np.mean([summarize(m)["down"]["overshoot_m"] for m in negative_pid])
    # paper, real blimp: 14 cm up, 20 cm down; docs/plant.md gives the model's figures
    assert 0.10 <= up <= 0.20
    assert 0.13 <= down <= 0.30


def test_neutral_pd_oscillates_by_a_few_centimetres():
    params = default_blimp_params("neutral")
    osc = [
        summarize(result_metrics(run_closed_loop(PD(), Blimp(params, seed=s), step_schedule())))[
            "steps"
        ]["oscillation_m"]
        for s in SEEDS
    ]
    assert 0.04 <= np.mean(osc) <= 0.08  # paper: about +-6 cm from the deadzone


def test_recorded_arrays_describe_each_tick():
    r = run_closed_loop(PID(), Blimp(seed=1), step_schedule((0.5, 1.0), 20.0))
    assert r.t.size == r.command.size == r.altitude.size == 400
    np.testing.assert_array_equal(r.error, r.reference - r.measured)
    unsat = np.abs(r.command) < 3.3
    total = r.terms["p"] + r.terms["i"] + r.terms["d"]
    np.testing.assert_allclose(total[unsat], r.command[unsat], atol=1e-12)
    assert set(r.plant_state) >= {"servo_angle_deg", "thrust_n", "motor_v", "velocity_mps"}
    assert r.boundaries.tolist() == [0, 200]


def test_pid_removes_the_double_integrators_bias():
    plant = DoubleIntegrator(bias_v=-1.0)
    r = run_closed_loop(PID(), plant, step_schedule((0.5, 1.0), 50.0), h0=0.5)
    assert abs(r.error[-50:]).max() < 0.01
    assert r.terms["i"][-1] == pytest.approx(1.0, abs=0.01)  # integral holds the bias


def test_runs_on_a_random_schedule_from_the_floor():
    r = run_closed_loop(PID(), Blimp(seed=2), random_schedule(200.0, seed=4), h0=0.0)
    assert r.altitude[0] == 0.0 and r.altitude.min() >= 0.0
    steps = result_metrics(r)
    assert len(steps) >= 5
    for s in steps[:-1]:  # the last hold is cut short by the schedule's end
        assert s.ss_error_m < 0.05, s


def test_a_210_second_pid_run_takes_well_under_a_second():
    schedule = step_schedule((0.5, 1.0, 1.5), 70.0)
    start = time.perf_counter()
    run_closed_loop(PID(), Blimp(seed=0), schedule)
    assert time.perf_counter() - start < 0.5
