"""Altitude model of the indoor blimp: actuator + vertical dynamics + lidar.

    m_eff h'' = F_thrust - c1 v - c2 v |v| + F_b + F_air + F_dist,    h in [floor, ceiling]

F_thrust comes from :class:`~blimp_snn_core.plants.actuator.Actuator`, F_b is the net
buoyancy of the preset (negative: heavier than air), F_dist a disturbance force settable
at any time. F_air models indoor drafts and thermals: an Ornstein-Uhlenbeck force with
stationary std sigma and correlation time tau, updated exactly once per control period,

    F_air,k+1 = a F_air,k + sigma sqrt(1 - a^2) n_k,   a = exp(-dt / tau),  n_k ~ N(0, 1),

held over the period. Without it a neutral blimp comes to rest anywhere inside the band
where the PD's command is in the deadzone, and never shows the deadzone oscillation the
paper measured on the real blimp.

Drag is linear plus quadratic: at the blimp's 0.1-0.5 m/s the envelope's Reynolds number
is ~1e4, where drag grows with v^2; the linear term carries the slow-speed damping (skin
friction, air dragged along by the envelope), without which a neutral blimp would coast
almost undamped near hover. At the floor (or ceiling) the blimp stops: h is held at the
limit and a velocity into it is zeroed.

Each control period the command is held while the state is integrated with semi-implicit
Euler on ``substep_s`` (10 ms by default, far below the model's time constants: motor lag
0.15 s, m_eff / c1 tens of seconds).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from blimp_snn_core.plants.actuator import Actuator
from blimp_snn_core.plants.lidar import Lidar
from blimp_snn_core.plants.params import BlimpParams, default_blimp_params

AIR_NOISE_BLOCK = 1024
"""Air-current normals drawn at a time; population/flight.py mirrors the popping order."""


class Blimp:
    """The simulated blimp as a plant: ``reset(h0)``, ``step(u_volts) -> measured altitude``."""

    def __init__(
        self, params: BlimpParams | None = None, *, dt: float = 0.1, seed: int | None = None
    ) -> None:
        """``params`` default to the shipped ``params/blimp.yaml`` (default buoyancy)."""
        if dt <= 0:
            raise ValueError("dt must be > 0")
        self.params = params if params is not None else default_blimp_params()
        self.dt = float(dt)
        self.actuator = Actuator(self.params.actuator)
        d = self.params.dynamics
        self._air_a = math.exp(-self.dt / d.air_current_tau_s)
        self._air_gain = d.air_current_sigma_n * math.sqrt(1.0 - self._air_a**2)
        self._seed_streams(seed)
        self.lidar = Lidar(self.params.lidar, seed=self._lidar_seed)
        self._n_sub = max(1, round(self.dt / d.substep_s))
        self._h_sub = self.dt / self._n_sub
        self.net_buoyancy_n = d.net_buoyancy_n
        """Net buoyancy force, N (positive up); may be changed between steps."""
        self.disturbance_n = 0.0
        """Extra vertical force, N (positive up); may be changed between steps."""
        self.reset()

    def _seed_streams(self, seed: int | None) -> None:
        """Independent, reproducible noise streams for the lidar and the air currents."""
        lidar_ss, air_ss = np.random.SeedSequence(seed).spawn(2)
        self._lidar_seed = lidar_ss
        self._air_rng = np.random.default_rng(air_ss)

    def reset(self, h0: float = 0.0, seed: int | None = None) -> float:
        """At rest at altitude ``h0`` (clamped to floor/ceiling), motors off, servo up.

        Returns the first lidar reading. ``seed``, when given, restarts all noise streams
        (otherwise they carry on). The air-current force starts from its stationary law.
        """
        d = self.params.dynamics
        self.h = self._limit(float(h0))
        self.v = 0.0
        self.actuator.reset()
        if seed is not None:
            self._seed_streams(seed)
            self.lidar.reseed(self._lidar_seed)
        else:
            self.lidar.reset()
        self._air_noise: list[float] = []
        self.air_force_n = d.air_current_sigma_n * self._draw()
        self.measured = self.lidar.measure(self.h)
        self._floor = d.floor_m
        self._ceiling = d.ceiling_m if d.ceiling_m is not None else float("inf")
        self.limit = 0
        """Whether the last period touched a limit at any substep: -1 the floor, +1 the
        ceiling, 0 neither. Why: the model stops at a limit, zeroes the velocity and can
        leave again within the 0.1 s period, so a count of ticks at a limit missed
        touches between ticks (the PID at +1 g touched in 5 of 5 seeds, counted in 1)."""
        return self.measured

    def _draw(self) -> float:
        """One standard normal draw for the air current (drawn in blocks for speed)."""
        if not self._air_noise:
            self._air_noise = self._air_rng.standard_normal(AIR_NOISE_BLOCK).tolist()
        return self._air_noise.pop()

    def _limit(self, h: float) -> float:
        d = self.params.dynamics
        h = max(h, d.floor_m)
        return min(h, d.ceiling_m) if d.ceiling_m is not None else h

    def step(self, u: float) -> float:
        """Hold command ``u`` (V) for one control period; return the new lidar reading (m)."""
        act_step, u = self.actuator.step, float(u)
        self._integrate(lambda hs: act_step(u, hs))
        self.measured = self.lidar.measure(self.h)
        return self.measured

    def step_applied(self, motor_v: float, servo_angle_deg: float) -> None:
        """Advance one period ``dt`` with the motor voltage and servo angle held; no reading.

        For a simulator fed by a separate motor driver (the ROS ``sim`` node): the driver
        has already done the sequencing (deadzone, saturation, servo wait), so only the
        rotor physics runs here; the caller samples the lidar at its own rate with
        ``lidar.measure(true_altitude)``.
        """
        rotor_step, v, a = self.actuator.rotor.step, float(motor_v), float(servo_angle_deg)
        self._integrate(lambda hs: rotor_step(v, a, hs))

    def _integrate(self, thrust: Callable[[float], float]) -> None:
        """Semi-implicit Euler over one period; ``thrust(substep)`` gives each substep's N."""
        d = self.params.dynamics
        inv_m = 1.0 / d.effective_mass_kg
        c1, c2 = d.drag_linear_n_per_mps, d.drag_quadratic_n_per_mps2
        f_const = self.net_buoyancy_n + self.disturbance_n + self.air_force_n
        hs, floor, ceiling = self._h_sub, self._floor, self._ceiling
        h, v = self.h, self.v
        limit = 0
        for _ in range(self._n_sub):
            force = thrust(hs) + f_const - c1 * v - c2 * v * abs(v)
            v += force * inv_m * hs
            h += v * hs
            if h <= floor:
                h = floor
                v = max(v, 0.0)
                limit = -1
            elif h >= ceiling:
                h = ceiling
                v = min(v, 0.0)
                limit = 1
        self.h, self.v, self.limit = h, v, limit
        self.air_force_n = self._air_a * self.air_force_n + self._air_gain * self._draw()

    @property
    def true_altitude(self) -> float:
        """Altitude h of the lidar above the floor, m (no sensor effects)."""
        return self.h

    @property
    def state(self) -> dict[str, float]:
        """Loggable state: velocity, air-current force, and the actuator's servo/motor/thrust."""
        return {"velocity_mps": self.v, "air_force_n": self.air_force_n,
                "limit": float(self.limit), **self.actuator.state}  # fmt: skip
