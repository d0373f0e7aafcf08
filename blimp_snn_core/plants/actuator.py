"""The blimp's motor path: command volts -> vertical thrust force (N), in two halves.

A DRV8833 H-bridge drives two coreless motors on a shaft that a servo turns 180 degrees
for up or down thrust. The path splits where the real blimp splits it:

* :class:`ServoSequencer` is what the motor *firmware* does with a command (the ROS
  ``motor`` node runs it):

  1. Saturation to +-u_max and the PWM deadzone: |u| < deadzone gives no thrust and leaves
     the servo's target unchanged (a turn already under way completes; a servo at rest stays).
  2. Servo: angle a in [0, 180] deg, 0 = rotors push up, 180 = push down. A command outside
     the deadzone sets the target end from its sign; the servo moves at 180 / t_rev deg/s
     toward it, so a command that flips back mid-turn reverses from where the servo is.
     A hobby servo reports no position, so the firmware tracks this estimate and keeps the
     motors off (0 V) until the estimate reaches the target end: servo turn, then thrust.

* :class:`Rotor` is the *physics* of the spinning rotors (the ROS ``sim`` node runs it,
  fed the applied voltage and servo angle the motor node reports):

  3. Motor: first-order lag of the effective voltage, tau dV/dt = V_applied - V, integrated
     exactly per step.
  4. Thrust: F = direction * F_max * (V / u_max)^n with the servo at an end (0 deg: up,
     180 deg: down); while the servo is between its ends the rotors push sideways and the
     vertical thrust is modelled as zero. An ideal propeller gives thrust ~ rotor speed^2
     (n = 2); a loaded coreless motor's speed grows less than linearly with its voltage,
     so the shipped n = 1.5 (see docs/plant.md).

:class:`Actuator` chains the two on the same time step for the core simulator, so the
reversal wait is applied once, by the sequencer, whichever way the halves are wired.
"""

from __future__ import annotations

import math

from blimp_snn_core.plants.params import ActuatorParams, default_blimp_params

UP_DEG, DOWN_DEG = 0.0, 180.0


class ServoSequencer:
    """Firmware half: saturation, deadzone, servo travel estimate, thrust after the turn.

    ``step(u, dt)`` holds command ``u`` (V) for ``dt`` s (``dt = 0`` applies a new command
    at once) and returns the voltage to put on the motors, V (>= 0; the direction is the
    servo's). Any finite ``u`` is saturated first; a NaN ``u`` fails the deadzone test, so it
    gives no thrust and leaves the servo's target, like the motor node's "non-finite = 0 V".
    """

    def __init__(self, deadzone_v: float, u_max_v: float, servo_reversal_time_s: float) -> None:
        if not (deadzone_v >= 0 and u_max_v > 0 and servo_reversal_time_s >= 0):
            raise ValueError("need deadzone_v >= 0, u_max_v > 0, servo_reversal_time_s >= 0")
        self.deadzone_v, self.u_max_v = float(deadzone_v), float(u_max_v)
        self.servo_reversal_time_s = float(servo_reversal_time_s)
        self._deg_per_s = math.inf if servo_reversal_time_s == 0 else 180.0 / servo_reversal_time_s
        self.reset()

    def reset(self, direction: int = 1) -> None:
        """Motors off, servo at rest at the end for ``direction`` (+1 up, -1 down)."""
        if direction not in (1, -1):
            raise ValueError("direction must be +1 (up) or -1 (down)")
        self.target_direction = direction
        self.servo_angle_deg = UP_DEG if direction > 0 else DOWN_DEG
        self.motor_v = 0.0

    @property
    def target_angle_deg(self) -> float:
        """The end the servo is commanded to (0 up, 180 down)."""
        return UP_DEG if self.target_direction > 0 else DOWN_DEG

    @property
    def turning(self) -> bool:
        """True while the servo is away from the end its target direction asks for."""
        return self.servo_angle_deg != self.target_angle_deg

    def step(self, u: float, dt: float) -> float:
        """Hold ``u`` (V) for ``dt`` s; return the motor voltage to apply now, V."""
        u = min(max(float(u), -self.u_max_v), self.u_max_v)
        magnitude = abs(u)
        if magnitude >= self.deadzone_v:
            self.target_direction = 1 if u > 0 else -1
        else:
            magnitude = 0.0
        goal = UP_DEG if self.target_direction > 0 else DOWN_DEG
        a = self.servo_angle_deg
        if a != goal:
            move = self._deg_per_s * dt
            a = goal if abs(goal - a) <= move else a + math.copysign(move, goal - a)
            self.servo_angle_deg = a
        self.motor_v = magnitude if a == goal else 0.0
        return self.motor_v


class Rotor:
    """Physics half: motor lag and thrust law; ``step(v, angle, dt)`` returns thrust, N."""

    def __init__(self, params: ActuatorParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Rotors at rest."""
        self.motor_v = 0.0
        self.thrust_n = 0.0
        self._lag_cache: tuple[float, float] = (-1.0, 0.0)

    def step(self, v_applied: float, servo_angle_deg: float, dt: float) -> float:
        """Apply ``v_applied`` (V) for ``dt`` s with the servo at ``servo_angle_deg``.

        ``v_applied`` is saturated to +-u_max first, as the H-bridge cannot put more on the
        motors: any finite value is then safe (1e300 V would overflow ``ratio ** n``), and
        every value the sequencer gives passes unchanged. A NaN is no voltage at all: it is
        taken as 0 V (the bridge off), as the sequencer and the motor node take a NaN
        command. Passed on, it would stick in the motor's lag state and every later thrust
        would be NaN. A NaN or off-end servo angle gives no vertical thrust (below).
        """
        p = self.params
        v = float(v_applied)
        v = 0.0 if math.isnan(v) else min(max(v, -p.u_max_v), p.u_max_v)
        self.motor_v += (v - self.motor_v) * self._lag(dt)
        if self.motor_v <= 0.0 or (servo_angle_deg != UP_DEG and servo_angle_deg != DOWN_DEG):
            self.thrust_n = 0.0
        else:
            ratio = self.motor_v / p.u_max_v
            direction = 1.0 if servo_angle_deg == UP_DEG else -1.0
            self.thrust_n = direction * p.thrust_max_n * ratio**p.thrust_exponent
        return self.thrust_n

    def _lag(self, dt: float) -> float:
        """Exact first-order-lag weight 1 - exp(-dt / tau), cached for the usual dt."""
        cached_dt, weight = self._lag_cache
        if dt != cached_dt:
            tau = self.params.motor_time_constant_s
            weight = 1.0 if tau == 0 else 1.0 - math.exp(-dt / tau)
            self._lag_cache = (dt, weight)
        return weight


class Actuator:
    """Sequencer and rotor chained on one time step; ``step(u, dt)`` returns the thrust, N."""

    def __init__(self, params: ActuatorParams | None = None) -> None:
        """``params`` default to the shipped ``params/blimp.yaml``."""
        self.params = params if params is not None else default_blimp_params().actuator
        p = self.params
        self.sequencer = ServoSequencer(p.deadzone_v, p.u_max_v, p.servo_reversal_time_s)
        self.rotor = Rotor(p)
        self.reset()

    def reset(self, direction: int = 1) -> None:
        """Motors off, servo at rest at the end for ``direction`` (+1 up, -1 down)."""
        self.sequencer.reset(direction)
        self.rotor.reset()

    @property
    def target_direction(self) -> int:
        return self.sequencer.target_direction

    @property
    def servo_angle_deg(self) -> float:
        return self.sequencer.servo_angle_deg

    @property
    def motor_v(self) -> float:
        """Effective (lagged) motor voltage, V."""
        return self.rotor.motor_v

    @property
    def thrust_n(self) -> float:
        return self.rotor.thrust_n

    @property
    def turning(self) -> bool:
        """True while the servo is away from the end its target direction asks for."""
        return self.sequencer.turning

    def step(self, u: float, dt: float) -> float:
        """Hold command ``u`` (V) for ``dt`` s; return the vertical thrust at the end, N."""
        seq = self.sequencer
        return self.rotor.step(seq.step(u, dt), seq.servo_angle_deg, dt)

    @property
    def state(self) -> dict[str, float]:
        """Loggable state: servo angle (deg), target direction (+-1), motor volts, thrust."""
        return {
            "servo_angle_deg": self.servo_angle_deg,
            "direction": float(self.target_direction),
            "motor_v": self.motor_v,
            "thrust_n": self.thrust_n,
        }
