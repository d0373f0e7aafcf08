"""The batched closed-loop simulator reproduces ``run_closed_loop`` with the numpy SNN and Blimp.

Every test compares (P, K) jobs of :func:`blimp_snn_core.population.flight.fly` with the
reference loop flown one job at a time: same nets, same blimp parameters, same seeds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("numba")

from blimp_snn_core.closed_loop import run_closed_loop
from blimp_snn_core.controllers import SpikingController, SumController, build_controller
from blimp_snn_core.metrics import CONTACT_TOL_M, TAKEOFF_CLEARANCE_M, contact
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import PID, REFERENCE_GAINS
from blimp_snn_core.plants import Blimp, default_blimp_params
from blimp_snn_core.plants.params import BlimpParams
from blimp_snn_core.population.flight import (
    FEATURES,
    fly,
    noise_streams,
    prepare_flights,
)
from blimp_snn_core.resources import params_dir
from blimp_snn_core.schedule import step_schedule
from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import NetSpec

TOL = 1e-9
DOWN_UP = step_schedule((1.5, 0.5, 1.5, 1.0), 8.0)  # 1 m down, 1 m up, 0.5 m down: 320 ticks


def variant(
    buoyancy: str = "negative", *, act: dict | None = None, dyn: dict | None = None,
    lidar: dict | None = None,
) -> BlimpParams:  # fmt: skip
    """The shipped blimp with some constants replaced."""
    p = default_blimp_params(buoyancy)
    return replace(
        p,
        actuator=replace(p.actuator, **(act or {})),
        dynamics=replace(p.dynamics, **(dyn or {})),
        lidar=replace(p.lidar, **(lidar or {})),
    )


VARIANTS: dict[str, BlimpParams] = {
    "default": variant(),
    "neutral": variant("neutral"),
    "buoyant+5g, mass+30%": variant(dyn={"net_buoyancy_g": 5.0, "mass_kg": 0.325}),
    "-10g, drag-30%": variant(
        dyn={
            "net_buoyancy_g": -10.0,
            "drag_linear_n_per_mps": 0.007,
            "drag_quadratic_n_per_mps2": 0.07,
        }
    ),
    "servo 1.0 s, noise 3 cm": variant(
        act={"servo_reversal_time_s": 1.0}, lidar={"noise_sigma_m": 0.03}
    ),
    "servo 0.3 s, delay 1": variant(act={"servo_reversal_time_s": 0.3}, lidar={"delay_samples": 1}),
    "low ceiling, delay 2": variant(dyn={"ceiling_m": 1.6}, lidar={"delay_samples": 2}),
    "edge cases": variant(
        act={
            "servo_reversal_time_s": 0.0,
            "motor_time_constant_s": 0.0,
            "deadzone_v": 0.0,
            "thrust_exponent": 2.0,
        },
        dyn={"ceiling_m": None, "air_current_sigma_n": 0.0},
        lidar={"resolution_m": 0.0},
    ),
}


def snn_controller(mode: str, pd: tuple | None, i: tuple | None, p: int) -> SumController:
    """What build_controller assembles for ``mode``, from in-memory nets (individual p)."""
    parts = []
    if mode in ("snn_pd", "snn_full"):
        spec, values = pd
        parts.append(SpikingController(SNN(spec, spec.unflatten(values[p])), "snn_pd"))
    if mode == "pd_snn_i":
        parts.append(PID(replace(REFERENCE_GAINS, u_max=1e12), use_i=False))
    if mode in ("pd_snn_i", "snn_full"):
        spec, values = i
        parts.append(SpikingController(SNN(spec, spec.unflatten(values[p])), "snn_i"))
    return SumController(parts, REFERENCE_GAINS.u_max)


def compare(res, make_controller, params, seeds, schedule, n_pop, assign=None) -> dict:
    """Max |difference| of altitude, measurement and command over every job, and contacts."""
    worst = {"altitude": 0.0, "measured": 0.0, "command": 0.0, "floor": 0, "ceiling": 0}
    for p in range(n_pop):
        for k in range(res.altitude.shape[1]):
            r = k if assign is None else assign[p, k]
            ref = run_closed_loop(make_controller(p), Blimp(params[r], seed=seeds[r]), schedule)
            for name in ("altitude", "measured", "command"):
                d = float(np.max(np.abs(getattr(res, name)[p, k] - getattr(ref, name))))
                worst[name] = max(worst[name], d)
            d = params[r].dynamics
            worst["floor"] += int(np.any(ref.altitude <= d.floor_m))
            worst["ceiling"] += int(d.ceiling_m is not None and np.any(ref.altitude >= d.ceiling_m))
    return worst


def random_nets(hidden_pd: str, hidden_i: str, conn: str, n_pop: int, seed: int):
    rng = np.random.default_rng(seed)
    pd_spec = NetSpec.for_net("pd", hidden_pd, conn)
    i_spec = NetSpec.for_net("i", hidden_i, conn)
    return (pd_spec, pd_spec.random(rng, n_pop)), (i_spec, i_spec.random(rng, n_pop))


@pytest.mark.parametrize(
    ("mode", "hidden_pd", "hidden_i", "conn"),
    [
        ("snn_full", "riwta", "iwta", "pair"),
        ("snn_full", "lif", "rlif", "full"),
        ("snn_pd", "iwta", "lif", "pair"),
        ("pd_snn_i", "lif", "riwta", "full"),
    ],
)
def test_random_nets_on_blimp_variations_match_run_closed_loop(mode, hidden_pd, hidden_i, conn):
    n_pop = 2
    pd, i = random_nets(hidden_pd, hidden_i, conn, n_pop, seed=len(mode) + len(hidden_i))
    params = list(VARIANTS.values())
    seeds = list(range(10, 10 + len(params)))
    res = fly(mode, prepare_flights(params, seeds, DOWN_UP), pd=pd, i=i)
    assert res.altitude.shape == (n_pop, len(params), DOWN_UP.n)
    w = compare(res, lambda p: snn_controller(mode, pd, i, p), params, seeds, DOWN_UP, n_pop)
    assert max(w["altitude"], w["measured"], w["command"]) <= TOL, w


def test_nets_of_different_sizes_and_connectivities_match():
    # The kernel pads the two nets to a common size; each must still run at its own.
    rng = np.random.default_rng(12)
    small, wide = NetSpec("riwta", "pair", 20, 20), NetSpec("riwta", "full", 20, 30)
    pd, i = (wide, wide.random(rng, 2)), (small, small.random(rng, 2))
    params = [VARIANTS["default"], VARIANTS["neutral"]]
    res = fly("snn_full", prepare_flights(params, [5, 6], DOWN_UP), pd=pd, i=i)
    w = compare(res, lambda p: snn_controller("snn_full", pd, i, p), params, [5, 6], DOWN_UP, 2)
    assert max(w["altitude"], w["measured"], w["command"]) <= TOL, w


def test_random_nets_touch_floor_and_ceiling_and_still_match():
    # Strong random nets slam into the ceiling or sit on the floor: the contact code runs.
    n_pop = 4
    pd, i = random_nets("riwta", "iwta", "pair", n_pop, seed=3)
    params = [VARIANTS["default"], VARIANTS["low ceiling, delay 2"]]
    seeds = [1, 2]
    res = fly("snn_full", prepare_flights(params, seeds, DOWN_UP), pd=pd, i=i)
    w = compare(res, lambda p: snn_controller("snn_full", pd, i, p), params, seeds, DOWN_UP, n_pop)
    assert max(w["altitude"], w["measured"], w["command"]) <= TOL, w
    assert w["floor"] > 0 and w["ceiling"] > 0, w
    assert res.feature("floor_ticks").sum() > 0 and res.feature("ceiling_ticks").sum() > 0


SHIPPED = ["lif", "iwta", "rlif", "riwta"]


@pytest.mark.parametrize("hidden", SHIPPED)
def test_shipped_nets_match_build_controller(hidden):
    pd_file = params_dir() / "paper" / f"snn_pd_{hidden}.json"
    i_file = params_dir() / "paper" / f"snn_i_{hidden}.json"
    if not (pd_file.exists() and i_file.exists()):
        pytest.skip("shipped nets missing")
    pd_cf, i_cf = ControllerFile.load(pd_file), ControllerFile.load(i_file)
    pd, i = (pd_cf.spec, pd_cf.values[None]), (i_cf.spec, i_cf.values[None])
    params = [VARIANTS["default"], VARIANTS["neutral"], VARIANTS["servo 0.3 s, delay 1"]]
    seeds = [0, 1, 2]
    flights = prepare_flights(params, seeds, DOWN_UP)
    for mode in ("snn_full", "pd_snn_i", "snn_pd"):
        res = fly(mode, flights, pd=pd, i=i)
        w = compare(
            res, lambda p, m=mode: build_controller(m, pd_file=pd_file, i_file=i_file),
            params, seeds, DOWN_UP, 1,
        )  # fmt: skip
        assert max(w["altitude"], w["measured"], w["command"]) <= TOL, (mode, w)


@pytest.mark.parametrize("mode", ["pid", "pd"])
def test_classic_controllers_are_bit_exact_with_pow_thrust(mode):
    # Without an SNN (whose BLAS sums differ in the last bit) and with the plant's own pow,
    # every number is the same float.
    params = list(VARIANTS.values())
    seeds = list(range(len(params)))
    res = fly(mode, prepare_flights(params, seeds, DOWN_UP), fast_thrust=False)
    w = compare(res, lambda p: build_controller(mode), params, seeds, DOWN_UP, 1)
    assert w["altitude"] == w["measured"] == w["command"] == 0.0, w


def test_runs_longer_than_a_noise_block_match():
    # The air current and the lidar draw 1024 normals at a time: cross a block boundary.
    sched = step_schedule((0.5, 1.5, 0.5), (40.0, 40.0, 32.0))  # 1120 ticks
    params = [VARIANTS["servo 1.0 s, noise 3 cm"], VARIANTS["neutral"]]
    seeds = [5, 6]
    flights = prepare_flights(params, seeds, sched)
    res = fly("pid", flights)
    w = compare(res, lambda p: build_controller("pid"), params, seeds, sched, 1)
    assert max(w["altitude"], w["measured"], w["command"]) <= TOL, w
    pd, i = random_nets("riwta", "iwta", "pair", 1, seed=11)
    res = fly("snn_full", prepare_flights(params[:1], seeds[:1], sched), pd=pd, i=i)
    w = compare(res, lambda p: snn_controller("snn_full", pd, i, p), params, seeds, sched, 1)
    assert max(w["altitude"], w["measured"], w["command"]) <= TOL, w


def test_noise_streams_are_the_ones_blimp_pops():
    p = VARIANTS["servo 1.0 s, noise 3 cm"]
    air, lid = noise_streams(7, 5, p.lidar.noise_sigma_m)
    b = Blimp(p, seed=7)
    b.reset(1.0)
    # after the loop's reset: the air force came from air[0], the reading used lid[0]
    assert b.air_force_n == p.dynamics.air_current_sigma_n * air[0]
    assert b._air_noise[-1] == air[1] and b.lidar._noise[-1] == lid[1]


@pytest.mark.skipif(
    "theta_floor" not in {f.name for f in dataclasses.fields(NetSpec)},
    reason="NetSpec has no threshold floor yet",
)
def test_threshold_floor_is_applied_like_the_numpy_snn():
    # IWTA nets whose threshold weights are strongly negative drive thresholds below 0.05.
    rng = np.random.default_rng(4)
    n_pop = 2
    results = {}
    for floor in (0.05, None):
        spec = NetSpec("iwta", "pair", 40, 40, theta_floor=floor)
        x = spec.unflatten(spec.random(rng, n_pop))
        x["hid_w_th"][:] = -np.abs(x["hid_w_th"])
        x["hid_theta"][:] = 0.1
        x["hid_tau_th"][:] = 0.9
        values = spec.flatten(x)
        params, seeds = [VARIANTS["default"], VARIANTS["neutral"]], [3, 4]
        res = fly("snn_pd", prepare_flights(params, seeds, DOWN_UP), pd=(spec, values))
        w = compare(
            res, lambda p, s=spec, v=values: snn_controller("snn_pd", (s, v), None, p),
            params, seeds, DOWN_UP, n_pop,
        )  # fmt: skip
        assert max(w["altitude"], w["measured"], w["command"]) <= TOL, (floor, w)
        results[floor] = res.command
    assert np.max(np.abs(results[0.05] - results[None])) > 1e-3  # the clamp acted


class GustyBlimp(Blimp):
    """A blimp whose disturbance force follows a per-tick schedule."""

    def __init__(self, params, force, seed):
        super().__init__(params, seed=seed)
        self.force, self.k = force, 0

    def reset(self, h0=0.0, seed=None):
        self.k = 0
        return super().reset(h0, seed)

    def step(self, u):
        self.disturbance_n = float(self.force[self.k])
        self.k += 1
        return super().step(u)


def test_per_tick_force_matches_a_disturbed_blimp():
    p = VARIANTS["default"]
    dist = np.where(np.arange(DOWN_UP.n) > 100, 0.03, 0.0) - np.linspace(0, 0.02, DOWN_UP.n)
    force = p.dynamics.net_buoyancy_n + dist
    res = fly("pid", prepare_flights([p], [9], DOWN_UP, force_n=force[None]))
    ref = run_closed_loop(PID(), GustyBlimp(p, dist, 9), DOWN_UP)
    assert np.max(np.abs(res.altitude[0, 0] - ref.altitude)) <= TOL
    assert np.max(np.abs(res.command[0, 0] - ref.command)) <= TOL


def reference_features(h, u, ref, params, tail_ticks) -> dict[str, float]:
    """The features straight from recorded arrays (independent of the kernel's code)."""
    d = params.dynamics
    err = ref - h
    change = np.flatnonzero(np.diff(ref) != 0) + 1
    starts, ends = np.r_[0, change], np.r_[change, ref.size]
    tail = np.zeros(ref.size, bool)
    overs = []
    for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
        tail[max(a, b - tail_ticks) : b] = True
        if j:
            sign = np.sign(ref[a] - ref[a - 1])
            overs.append(max(0.0, float(np.max(sign * (h[a:b] - ref[a])))))
    du = np.abs(np.diff(u))
    c = contact(h, d.floor_m, d.ceiling_m)  # the kernel counts as validate does
    return {
        "abs_err": np.abs(err).sum(),
        "sq_err": (err**2).sum(),
        "tail_abs_err": np.abs(err[tail]).sum(),
        "tail_ticks": tail.sum(),
        "overshoot": sum(overs),
        "max_overshoot": max(overs, default=0.0),
        "effort": np.abs(u).sum(),
        "chatter": du.sum(),
        "floor_ticks": c.floor_ticks,
        "ceiling_ticks": c.ceiling_ticks,
    }


def _floor_ticks(h: np.ndarray, floor: float) -> int:
    """Ticks at the floor after take-off (the first tick 1 cm above it, as metrics.contact);
    all if it never leaves."""
    up = np.flatnonzero(h > floor + TAKEOFF_CLEARANCE_M)
    return int(h.size if up.size == 0 else (h[up[0] :] <= floor + CONTACT_TOL_M).sum())


def test_floor_contact_counts_from_take_off_as_metrics_contact():
    params = VARIANTS["default"]
    starts = [params.dynamics.floor_m, 0.8]
    flights = prepare_flights(params, [4, 5], DOWN_UP, h0=starts, tail_s=2.0)
    pd, i = random_nets("lif", "iwta", "pair", 4, seed=3)
    res = fly("snn_full", flights, pd=pd, i=i)
    for p in range(4):
        for k in range(2):
            h = res.altitude[p, k]
            c = contact(h, params.dynamics.floor_m, params.dynamics.ceiling_m)
            got = res.features[p, k, FEATURES.index("floor_ticks")]
            assert got == _floor_ticks(h, params.dynamics.floor_m) == c.floor_ticks
            ceil = res.features[p, k, FEATURES.index("ceiling_ticks")]
            assert ceil == c.ceiling_ticks
            if k == 0:
                assert c.takeoff_index != 0  # it started on the floor (-1: never left it)


@pytest.mark.parametrize("ticks", [10, 12, 13])  # lifts peaking 0.8, 1.4 and 1.8 cm
def test_a_hop_back_onto_the_floor_counts_from_one_centimetre_as_metrics_contact(ticks):
    """A proportional-only PID asks for a lift for ``ticks`` ticks, then for thrust down:
    the blimp hops and falls back. Above 1 cm (TAKEOFF_CLEARANCE_M) it has taken off and
    every tick back on the floor is contact; below it the flight never took off and every
    tick counts. The kernel reads the clearance at run time, as metrics.contact does."""
    p = variant(dyn={"air_current_sigma_n": 0.0}, lidar={"noise_sigma_m": 0.0})
    ref = np.concatenate([np.full(ticks, 0.22), np.zeros(60)])  # lidar floor 0.1 m: e = 0.12
    flights = prepare_flights(p, [0], ref, h0=p.dynamics.floor_m, tail_s=0.0)
    gains = replace(REFERENCE_GAINS, kp=10.0, ki=0.0, kd=0.0)
    res = fly("pid", flights, gains=gains)
    h = res.altitude[0, 0]
    c = contact(h, p.dynamics.floor_m, p.dynamics.ceiling_m)
    assert res.features[0, 0, FEATURES.index("floor_ticks")] == c.floor_ticks
    peak = h.max() - p.dynamics.floor_m
    assert 0.005 < peak < 0.02 and h[-1] == p.dynamics.floor_m  # a hop, back on the floor
    took_off = peak > TAKEOFF_CLEARANCE_M
    assert (c.takeoff_index >= 0) == took_off
    assert c.floor_ticks == (_floor_ticks(h, 0.0) if took_off else h.size)


def test_ceiling_contact_counts_as_metrics_contact():
    """A setpoint above a 1 m ceiling: the PID presses the blimp against it."""
    p = variant(dyn={"ceiling_m": 1.0})
    flights = prepare_flights(p, [0, 1], step_schedule((0.5, 1.3, 0.5), 15.0),
                              h0=[p.dynamics.floor_m, 0.5], tail_s=0.0)  # fmt: skip
    res = fly("pid", flights)
    for k in range(2):
        h = res.altitude[0, k]
        c = contact(h, p.dynamics.floor_m, p.dynamics.ceiling_m)
        assert c.ceiling_ticks > 20
        assert res.features[0, k, FEATURES.index("ceiling_ticks")] == c.ceiling_ticks
        assert res.features[0, k, FEATURES.index("floor_ticks")] == c.floor_ticks


def test_features_and_assignment():
    n_pop = 3
    pd, i = random_nets("iwta", "iwta", "pair", n_pop, seed=8)
    params = [VARIANTS["default"], VARIANTS["low ceiling, delay 2"], VARIANTS["neutral"]]
    flights = prepare_flights(params, [1, 2, 3], DOWN_UP, tail_s=2.0)
    assign = np.array([[0, 1], [2, 0], [1, 1]])
    res = fly("snn_full", flights, pd=pd, i=i, assign=assign)
    bare = fly("snn_full", flights, pd=pd, i=i, assign=assign, record=False)
    assert bare.altitude is None and bare.features.shape == (n_pop, 2, len(FEATURES))
    np.testing.assert_array_equal(bare.features, res.features)
    for p in range(n_pop):
        for k in range(2):
            r = assign[p, k]
            want = reference_features(
                res.altitude[p, k], res.command[p, k], DOWN_UP.reference, params[r], 20
            )
            for name, v in want.items():
                assert res.feature(name)[p, k] == pytest.approx(v, rel=1e-12, abs=1e-12), name
            rows = fly("snn_full", flights, pd=(pd[0], pd[1][p : p + 1]), i=(i[0], i[1][p : p + 1]))
            np.testing.assert_array_equal(rows.command[0, r], res.command[p, k])
    assert np.all(res.feature("reversals") >= 0)


def test_bad_arguments_are_refused():
    flights = prepare_flights(VARIANTS["default"], [0], DOWN_UP)
    pd, i = random_nets("lif", "lif", "pair", 2, seed=0)
    with pytest.raises(ValueError, match="mode"):
        fly("snn", flights, pd=pd)
    with pytest.raises(ValueError, match="needs the 'i' net"):
        fly("snn_full", flights, pd=pd)
    with pytest.raises(ValueError, match="differ in size"):
        fly("snn_full", flights, pd=pd, i=(i[0], i[1][:1]))
    with pytest.raises(ValueError, match="parameter values"):
        fly("snn_pd", flights, pd=(pd[0], pd[1][:, :-1]))
    with pytest.raises(ValueError, match="assign"):
        fly("snn_pd", flights, pd=pd, assign=np.array([[0, 1], [0, 0]]))
    with pytest.raises(ValueError, match="dt"):
        fly("pid", flights, gains=replace(REFERENCE_GAINS, dt=0.05))
    with pytest.raises(ValueError, match="length"):
        prepare_flights(VARIANTS["default"], [0, 1], [DOWN_UP, step_schedule((1.0,), 3.0)])
