"""Run any controller on any plant over a setpoint schedule, recording everything.

Per control tick k (t = k dt):

    e_k = ref_k - y_k,   u_k = controller.step(e_k),   y_{k+1} = plant.step(u_k)

where y_k is the measurement the plant returned for t = k dt (``reset`` gives y_0).
Everything recorded at index k describes tick k: the error the controller saw, its
command and terms, and the plant's true altitude and state when the command was issued.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from blimp_snn_core.control import Controller
from blimp_snn_core.plants import Plant
from blimp_snn_core.schedule import Schedule


@dataclass
class ClosedLoopResult:
    """One run as arrays of length n (one entry per control tick)."""

    t: np.ndarray
    """Tick time, s."""
    reference: np.ndarray
    """Setpoint, m."""
    measured: np.ndarray
    """Measured altitude the controller saw, m."""
    altitude: np.ndarray
    """True altitude, m."""
    error: np.ndarray
    """reference - measured, m."""
    command: np.ndarray
    """Controller output, V."""
    terms: dict[str, np.ndarray] = field(default_factory=dict)
    """Controller contributions, V (keys from ``controller.terms``)."""
    plant_state: dict[str, np.ndarray] = field(default_factory=dict)
    """Plant state (keys from ``plant.state``), e.g. servo angle and thrust."""
    boundaries: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    """Ticks where a new setpoint starts (from the schedule)."""
    dt: float = 0.1
    h0: float = 0.0
    """Initial true altitude, m."""


def run_closed_loop(
    controller: Controller,
    plant: Plant,
    schedule: Schedule,
    *,
    h0: float | None = None,
) -> ClosedLoopResult:
    """Reset both, fly ``controller`` on ``plant`` through ``schedule``; return the run.

    ``h0`` is the start altitude, at rest (default: the first setpoint).
    """
    if abs(controller.dt - schedule.dt) > 1e-12 or abs(plant.dt - schedule.dt) > 1e-12:
        raise ValueError(
            f"sample times differ: controller {controller.dt}, plant {plant.dt}, "
            f"schedule {schedule.dt}"
        )
    n = schedule.n
    ref = schedule.reference.tolist()
    controller.reset()
    y = plant.reset(float(schedule.reference[0]) if h0 is None else float(h0))
    start = plant.true_altitude
    measured, altitude, command = [0.0] * n, [0.0] * n, [0.0] * n
    term_keys = list(controller.terms)
    state_keys = list(plant.state)
    terms = {k: [0.0] * n for k in term_keys}
    states = {k: [0.0] * n for k in state_keys}
    step_c, step_p = controller.step, plant.step
    for k in range(n):
        measured[k] = y
        altitude[k] = plant.true_altitude
        st = plant.state
        for key in state_keys:
            states[key][k] = st[key]
        u = step_c(ref[k] - y)
        command[k] = u
        tm = controller.terms
        for key in term_keys:
            terms[key][k] = tm[key]
        y = step_p(u)
    meas = np.asarray(measured)
    return ClosedLoopResult(
        t=schedule.t,
        reference=schedule.reference.copy(),
        measured=meas,
        altitude=np.asarray(altitude),
        error=schedule.reference - meas,
        command=np.asarray(command),
        terms={k: np.asarray(v) for k, v in terms.items()},
        plant_state={k: np.asarray(v) for k, v in states.items()},
        boundaries=schedule.boundaries.copy(),
        dt=schedule.dt,
        h0=start,
    )
