"""The blimp's motor path: command volts -> vertical thrust force (N).

A DRV8833 H-bridge drives two coreless motors on a shaft that a servo turns 180 degrees
for up or down thrust. Modelled as a small state machine, advanced with ``step(u, dt)``:

1. Saturation to +-u_max and the PWM deadzone: |u| < deadzone gives no thrust and leaves
   the servo's target unchanged (a turn already under way completes; a servo at rest stays).
2. Servo: angle a in [0, 180] deg, 0 = rotors push up, 180 = push down. A command outside
   the deadzone sets the target end from its sign; the servo moves at 180 / t_rev deg/s
   toward it, so a command that flips back mid-turn reverses from where the servo is.
   While the servo is away from the target end the motors are off: thrust is zero.
3. Motor: first-order lag of the effective voltage, tau dV/dt = V_target - V, integrated
   exactly per step; V_target = |u| when the servo is at its target end, else 0.
4. Thrust: F = direction * F_max * (V / u_max)^n. An ideal propeller gives thrust ~ rotor
   speed^2 (n = 2); a loaded coreless motor's speed grows less than linearly with its
   voltage, so the shipped n = 1.5 (see docs/plant.md).
"""

from __future__ import annotations

import math

from blimp_snn_core.plants.params import ActuatorParams, default_blimp_params


class Actuator:
    """State machine of the motor path; ``step(u, dt)`` returns the vertical thrust, N."""

    def __init__(self, params: ActuatorParams | None = None) -> None:
        """``params`` default to the shipped ``params/blimp.yaml``."""
        self.params = params if params is not None else default_blimp_params().actuator
        p = self.params
        self._deg_per_s = (
            math.inf if p.servo_reversal_time_s == 0 else 180.0 / p.servo_reversal_time_s
        )
        self.reset()

    def reset(self, direction: int = 1) -> None:
        """Motors off, servo at rest at the end for ``direction`` (+1 up, -1 down)."""
        if direction not in (1, -1):
            raise ValueError("direction must be +1 (up) or -1 (down)")
        self.target_direction = direction
        self.servo_angle_deg = 0.0 if direction > 0 else 180.0
        self.motor_v = 0.0
        self.thrust_n = 0.0
        self._lag_cache: tuple[float, float] = (-1.0, 0.0)

    @property
    def turning(self) -> bool:
        """True while the servo is away from the end its target direction asks for."""
        return self.servo_angle_deg != (0.0 if self.target_direction > 0 else 180.0)

    def step(self, u: float, dt: float) -> float:
        """Hold command ``u`` (V) for ``dt`` s; return the vertical thrust at the end, N."""
        p = self.params
        u = min(max(float(u), -p.u_max_v), p.u_max_v)
        magnitude = abs(u)
        if magnitude >= p.deadzone_v:
            self.target_direction = 1 if u > 0 else -1
        else:
            magnitude = 0.0
        goal = 0.0 if self.target_direction > 0 else 180.0
        a = self.servo_angle_deg
        if a != goal:
            move = self._deg_per_s * dt
            a = goal if abs(goal - a) <= move else a + math.copysign(move, goal - a)
            self.servo_angle_deg = a
        v_target = magnitude if a == goal else 0.0
        self.motor_v += (v_target - self.motor_v) * self._lag(dt)
        if a != goal or self.motor_v <= 0.0:
            self.thrust_n = 0.0
        else:
            ratio = self.motor_v / p.u_max_v
            self.thrust_n = self.target_direction * p.thrust_max_n * ratio**p.thrust_exponent
        return self.thrust_n

    def _lag(self, dt: float) -> float:
        """Exact first-order-lag weight 1 - exp(-dt / tau), cached for the usual dt."""
        cached_dt, weight = self._lag_cache
        if dt != cached_dt:
            tau = self.params.motor_time_constant_s
            weight = 1.0 if tau == 0 else 1.0 - math.exp(-dt / tau)
            self._lag_cache = (dt, weight)
        return weight

    @property
    def state(self) -> dict[str, float]:
        """Loggable state: servo angle (deg), target direction (+-1), motor volts, thrust."""
        return {
            "servo_angle_deg": self.servo_angle_deg,
            "direction": float(self.target_direction),
            "motor_v": self.motor_v,
            "thrust_n": self.thrust_n,
        }
