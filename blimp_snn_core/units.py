"""Unit conventions, converted at one boundary.

The core works in volts: the motor command ``u`` is a voltage in [-3.3, 3.3] V, as in
the paper ("the output of the SNN is the motor command u in [-3.3, 3.3]"). The authors'
code and the reference gains use *motor units* (1 unit = 0.33 V, +-10 units = +-3.3 V).
Values quoted in motor units (gains, clamps, the double integrator's bias range) are
converted here and nowhere else.
"""

from __future__ import annotations

VOLTS_PER_MOTOR_UNIT: float = 0.33
"""One motor unit of the authors' code, in volts."""

U_MAX_V: float = 3.3
"""Saturation of the motor command, volts (+-10 motor units)."""

DEADZONE_V: float = 0.1
"""Commands with |u| below this give no thrust (PWM resolution of the motor driver)."""


def units_to_volts(x: float) -> float:
    """Convert a quantity in motor units (or motor units per something) to volts."""
    return float(x) * VOLTS_PER_MOTOR_UNIT


def volts_to_units(x: float) -> float:
    """Convert volts back to motor units (for comparison with the paper's figures)."""
    return float(x) / VOLTS_PER_MOTOR_UNIT
