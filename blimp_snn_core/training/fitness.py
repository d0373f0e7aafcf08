"""Closed-loop fitness: how well a controller flies randomised blimps (lower is better).

Imitation (the paper's loss) rewards copying the PID's output on recorded errors; what we
want is a controller that *flies* like the PID on blimps it never saw. This module
supplies the closed-loop objective for that, on top of the batched simulator
:mod:`blimp_snn_core.population.flight`:

* :func:`sample_blimps`: randomised blimps around ``params/blimp.yaml`` (buoyancy -10 to
  +5 g, mass and drag +-30 %, lidar noise 1-3 cm, servo reversal 0.3-1.0 s, 0 or 1 extra
  sample of sensor delay, air currents from still to twice the shipped draft);
* :func:`sample_schedule`: setpoint steps of 0.3-1.0 m, up and down, within 0.4-1.8 m;
* :func:`sample_flights`: K such flights with their noise seeds, all drawn from one seed,
  so a generation's flights are reproducible (the same for every individual: common
  random numbers make individuals comparable within a generation);
* :func:`fitness` / :func:`evaluate`: the cost per individual, from the per-job features
  the simulator accumulates (no traces kept).

The variants that validation reserves as unseen (thrust exponent 1.2 / 2.0, motor lag
x3, a helium leak, a step disturbance, two samples of delay) are deliberately not
sampled here.

The cost of one flight, in metres (every term is converted to an altitude-error
equivalent so the weights read as exchange rates)::

    J = mean|ref - h| + w_ss ss + w_os overshoot + w_ch chatter + w_c contact + w_a touched

and of an individual over its K flights ``(1 - w_worst) mean_k J + w_worst max_k J``.
The weights and why, see :class:`FitnessWeights`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from blimp_snn_core.evaluation import HELD_G  # (validate's held-down force: the same)
from blimp_snn_core.pid import REFERENCE_GAINS, PIDGains
from blimp_snn_core.plants.params import GRAM_FORCE_N, BlimpParams, default_blimp_params
from blimp_snn_core.population.flight import FEATURES, FlightResult, Flights, fly, prepare_flights
from blimp_snn_core.schedule import Schedule, step_schedule
from blimp_snn_core.spec import NetSpec


@dataclass(frozen=True)
class BlimpRanges:
    """Ranges of the randomised blimp (uniform draws; scales multiply the shipped value)."""

    buoyancy_g: tuple[float, float] = (-10.0, 5.0)
    """Net buoyancy, grams-force: clearly heavy to slightly light (the brief's spread)."""
    mass_scale: tuple[float, float] = (0.7, 1.3)
    """Mass and added mass together (both grow with the envelope), x shipped."""
    drag_scale: tuple[float, float] = (0.7, 1.3)
    """Linear and quadratic drag together, x shipped."""
    lidar_noise_m: tuple[float, float] = (0.01, 0.03)
    servo_reversal_s: tuple[float, float] = (0.3, 1.0)
    extra_delay: tuple[int, int] = (0, 1)
    """Extra samples of sensor delay, inclusive integer range."""
    air_scale: tuple[float, float] = (0.0, 2.0)
    """Air-current strength (sigma), x shipped: still air to twice the shipped draft."""


def sample_blimps(
    rng: np.random.Generator,
    count: int,
    ranges: BlimpRanges = BlimpRanges(),
    base: BlimpParams | None = None,
) -> list[BlimpParams]:
    """``count`` randomised blimps around ``base`` (default: the shipped one)."""
    base = base if base is not None else default_blimp_params()
    a, d, li = base.actuator, base.dynamics, base.lidar
    out = []
    for _ in range(count):
        m = float(rng.uniform(*ranges.mass_scale))
        c = float(rng.uniform(*ranges.drag_scale))
        out.append(
            replace(
                base,
                buoyancy="randomised",
                actuator=replace(
                    a, servo_reversal_time_s=float(rng.uniform(*ranges.servo_reversal_s))
                ),
                dynamics=replace(
                    d,
                    net_buoyancy_g=float(rng.uniform(*ranges.buoyancy_g)),
                    mass_kg=d.mass_kg * m,
                    added_mass_kg=d.added_mass_kg * m,
                    drag_linear_n_per_mps=d.drag_linear_n_per_mps * c,
                    drag_quadratic_n_per_mps2=d.drag_quadratic_n_per_mps2 * c,
                    air_current_sigma_n=d.air_current_sigma_n
                    * float(rng.uniform(*ranges.air_scale)),
                ),
                lidar=replace(
                    li,
                    noise_sigma_m=float(rng.uniform(*ranges.lidar_noise_m)),
                    delay_samples=li.delay_samples
                    + int(rng.integers(ranges.extra_delay[0], ranges.extra_delay[1] + 1)),
                ),
            )
        )
    return out


STEP_RANGE_M: tuple[float, float] = (0.3, 1.0)
"""Sizes of the randomised setpoint steps, m (:func:`sample_schedule`)."""


def sample_schedule(
    rng: np.random.Generator,
    duration_s: float = 120.0,
    *,
    dt: float = 0.1,
    height_range_m: tuple[float, float] = (0.4, 1.8),
    step_range_m: tuple[float, float] = STEP_RANGE_M,
    hold_range_s: tuple[float, float] = (15.0, 25.0),
) -> Schedule:
    """Random setpoint steps of ``step_range_m`` both ways, each held ``hold_range_s``.

    Each step picks a direction at random (the other if that one would leave
    ``height_range_m``) and a size uniform in ``step_range_m`` (shrunk to fit the range if
    needed); the second step always goes the other way from the first, so every flight of
    two or more steps has both an upward and a downward step (the downward one is where
    the servo reversal bites). Holds of 15-25 s leave time to settle (the PID needs ~5 s)
    and still give five or more steps in two minutes. The last hold is cut at
    ``duration_s``.
    """
    lo, hi = height_range_m
    smin, smax = step_range_m
    if not (lo < hi and 0 < smin <= smax <= hi - lo):
        raise ValueError("step_range_m must fit inside height_range_m")
    n_total = round(duration_s / dt)
    if n_total < 1:
        raise ValueError("duration_s must be at least one tick")
    levels = [float(rng.uniform(lo, hi))]
    ticks: list[int] = []
    first_dir = 0.0
    while True:
        ticks.append(max(1, round(float(rng.uniform(*hold_range_s)) / dt)))
        if sum(ticks) >= n_total:
            ticks[-1] -= sum(ticks) - n_total
            break
        h = levels[-1]
        size = float(rng.uniform(smin, smax))
        direction = 1.0 if rng.uniform() < 0.5 else -1.0
        if len(levels) == 2:
            direction = -first_dir
        if not lo <= h + direction * smin <= hi:
            direction = -direction
        if len(levels) == 1:
            first_dir = direction
        room = (hi - h) if direction > 0 else (h - lo)
        levels.append(h + direction * min(size, room))
    return step_schedule(levels, [t * dt for t in ticks], dt)


HELD_RANGE_S = (40.0, 120.0)
"""How long a held-down flight is held. Why from 40 s: the integral reaches its clamp
after ~45 s on the floor (Ki x the clipped 0.3 m error), and a PD net too weak against
the clamp (run 47's PD net, shipped until run 65: at most -2.4 V held below -1 m,
against the clamp's +3.3 V) climbs to the ceiling only from there on; 30 s (validate's
first case) did not show it."""


def sample_flights(
    seed: int | Sequence[int],
    count: int,
    duration_s: float = 120.0,
    *,
    ranges: BlimpRanges = BlimpRanges(),
    base: BlimpParams | None = None,
    dt: float = 0.1,
    tail_s: float = 10.0,
    hold_range_s: tuple[float, float] = (15.0, 25.0),
    takeoff: float = 0.0,
    held: float = 0.0,
    held_range_s: tuple[float, float] = HELD_RANGE_S,
    step_range_m: tuple[float, float] = STEP_RANGE_M,
) -> Flights:
    """``count`` randomised flights (blimp, schedule, noise seed), all from ``seed``.

    ``seed`` may be a sequence, e.g. ``(run_seed, generation)``: one generation's flights
    are then fixed by the run and the generation, whatever else was drawn before.
    ``takeoff``: the fraction of flights (rounded up) that start at rest on the floor
    and take off, as a real flight and ``blimp-snn validate`` do; the others start at
    rest at their first setpoint. ``held``: the fraction of flights (rounded up, drawn
    on their own) that start on the floor held down by :data:`HELD_G` for a time uniform
    in ``held_range_s`` and are then let go, as ``validate``'s held-down cases. 0 draws
    nothing more for either (flights as before each existed). ``step_range_m``: the
    setpoint steps' sizes (:func:`sample_schedule`).
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    blimps = sample_blimps(rng, count, ranges, base)
    schedules = [sample_schedule(rng, duration_s, dt=dt, hold_range_s=hold_range_s,
                                 step_range_m=step_range_m) for _ in range(count)]  # fmt: skip
    noise_seeds = rng.integers(0, 2**63 - 1, count).tolist()
    h0 = None
    if takeoff > 0:
        floor = rng.permutation(count) < math.ceil(takeoff * count)
        h0 = [b.dynamics.floor_m if f else float(s.reference[0])
              for b, s, f in zip(blimps, schedules, floor, strict=True)]  # fmt: skip
    force = None
    if held > 0:
        if not 0 < held_range_s[0] <= held_range_s[1] < duration_s:
            raise ValueError(f"held_range_s {held_range_s} must lie inside the flight "
                             f"({duration_s} s)")  # fmt: skip
        pick = rng.permutation(count) < math.ceil(held * count)
        ends = rng.uniform(*held_range_s, count)
        n_t = schedules[0].n
        t = np.arange(n_t) * dt
        force = np.array([np.full(n_t, b.dynamics.net_buoyancy_n) for b in blimps])
        if h0 is None:
            h0 = [float(s.reference[0]) for s in schedules]
        for r in np.flatnonzero(pick):
            force[r, t < ends[r] - 1e-9] -= HELD_G * GRAM_FORCE_N  # as evaluation.Hold
            h0[r] = blimps[r].dynamics.floor_m
    return prepare_flights(blimps, noise_seeds, schedules, h0=h0, dt=dt, tail_s=tail_s,
                           force_n=force)  # fmt: skip


@dataclass(frozen=True)
class FitnessWeights:
    """Exchange rates of the penalties into metres of mean altitude error.

    Scale: the reference PID on 64 flights of ``sample_flights((0, 1), 64)`` (120 s,
    5-7 steps of 0.3-1.0 m each) has mean |e| 0.18 m, steady-state |e| 0.11 m (the heavy
    and the light blimps take its integrator tens of seconds), overshoot 0.28 m per step,
    chatter 1.7 V per tick (its derivative acting on 1-3 cm of lidar noise), and touches
    the floor in 3 of 64 flights (overshooting a 1 m downward step to 0.4 m by 40 cm):
    cost 0.41 m per flight, fitness 0.55.

    * ``tracking = 1``: mean |ref - h| on the true altitude is the unit.
    * ``steady = 1``: mean |e| over the last ``tail_s`` (10 s) of every hold. The
      product's targets are steady-state errors of 2-3 cm, while mean |e| is dominated by
      the steps' transients; without its own term a controller that settles 5 cm off but
      reaches the setpoint sooner would win. At 1 it weighs about as much as tracking.
    * ``overshoot = 0.3``: the largest excursion past each new setpoint, mean over the
      steps. It is partly in mean |e| already, but the targets bound it on its own
      (<= the PID's); at 0.3 the PID's 0.28 m costs 8 cm, so cutting overshoot by a third
      is worth about 3 cm of mean error.
    * ``chatter = 0.01`` m per V/tick, mean |u_k - u_{k-1}|: the PID's own chatter costs
      under 2 cm, a bang-bang net toggling +-3.3 V every tick 6.6 cm. It is there against
      outputs that flicker and wear the servo, not to beat the PID's noise response.
    * ``effort = 0``: thrust spent holding a heavy blimp up is the job, not a fault; the
      chatter term covers wasted commands.
    * ``contact = 1`` m per unit fraction of ticks on the floor or ceiling, plus
      ``touched = 0.5`` m once per flight that touches at all: contact is a crash on the
      real blimp, so one touch must cost more than a usable controller's whole cost on a
      contact-free flight (the PID's is ~0.4 m), and longer contact more still.
    * ``worst = 0.25``: the individual's cost blends in its worst flight, because a
      controller is only as good as its worst plausible blimp; a pure maximum would let a
      single unlucky draw dominate CMA-ES's ranking, a pure mean would forgive a blimp the
      controller cannot fly.
    """

    tracking: float = 1.0
    steady: float = 1.0
    overshoot: float = 0.3
    chatter: float = 0.01
    effort: float = 0.0
    contact: float = 1.0
    touched: float = 0.5
    worst: float = 0.25


def _f(result: FlightResult, name: str) -> np.ndarray:
    return result.features[..., FEATURES.index(name)]


def cost_terms(
    result: FlightResult, flights: Flights, weights: FitnessWeights = FitnessWeights()
) -> dict[str, np.ndarray]:
    """Each weighted term per job (P, K), in metres, and their sum ``"cost"``."""
    n_t = flights.ticks
    assign = result.assign
    if assign is None:
        assign = np.broadcast_to(np.arange(flights.rows), result.features.shape[:2])
    changes = np.count_nonzero(np.diff(flights.reference, axis=1), axis=1)[assign]
    contact = (_f(result, "floor_ticks") + _f(result, "ceiling_ticks")) / n_t
    terms = {
        "tracking": weights.tracking * _f(result, "abs_err") / n_t,
        "steady": weights.steady
        * _f(result, "tail_abs_err")
        / np.maximum(_f(result, "tail_ticks"), 1),
        "overshoot": weights.overshoot * _f(result, "overshoot") / np.maximum(changes, 1),
        "chatter": weights.chatter * _f(result, "chatter") / max(n_t - 1, 1),
        "effort": weights.effort * _f(result, "effort") / n_t,
        "contact": weights.contact * contact + weights.touched * (contact > 0),
    }
    terms["cost"] = sum(terms.values())
    return terms


def fitness(
    result: FlightResult, flights: Flights, weights: FitnessWeights = FitnessWeights()
) -> np.ndarray:
    """Cost per individual (P,), lower is better: blend of mean and worst flight cost."""
    cost = cost_terms(result, flights, weights)["cost"]
    return (1.0 - weights.worst) * cost.mean(axis=1) + weights.worst * cost.max(axis=1)


def evaluate(
    mode: str,
    flights: Flights,
    *,
    pd: tuple[NetSpec, np.ndarray] | None = None,
    i: tuple[NetSpec, np.ndarray] | None = None,
    gains: PIDGains | Sequence[PIDGains] = REFERENCE_GAINS,
    weights: FitnessWeights = FitnessWeights(),
) -> np.ndarray:
    """Fly P controllers of ``mode`` on ``flights`` (features only) and return their costs."""
    res = fly(mode, flights, pd=pd, i=i, gains=gains, record=False)
    return fitness(res, flights, weights)
