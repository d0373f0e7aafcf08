"""Plants the controllers fly: the double integrator and the simulated blimp.

Both offer the :class:`Plant` interface, so :mod:`blimp_snn_core.closed_loop` runs
either: ``reset(h0) -> first measurement``, ``step(u_volts) -> next measurement``,
``true_altitude`` and a loggable ``state`` dict.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from blimp_snn_core.plants.actuator import Actuator, Rotor, ServoSequencer
from blimp_snn_core.plants.blimp import Blimp
from blimp_snn_core.plants.double_integrator import BIAS_RANGE_V, DoubleIntegrator
from blimp_snn_core.plants.lidar import Lidar
from blimp_snn_core.plants.params import (
    ActuatorParams,
    BlimpParams,
    DynamicsParams,
    LidarParams,
    check_start_altitude,
    default_blimp_params,
    load_blimp_params,
)


@runtime_checkable
class Plant(Protocol):
    """A discrete-time plant stepped once per control period ``dt`` (s)."""

    dt: float

    def reset(self, h0: float = 0.0) -> float:
        """Start at rest at altitude ``h0`` (m); return the first measurement (m)."""
        ...

    def step(self, u: float) -> float:
        """Hold command ``u`` (V) for ``dt``; return the new measurement (m)."""
        ...

    @property
    def true_altitude(self) -> float:
        """The altitude without sensor effects, m."""
        ...

    @property
    def state(self) -> dict[str, float]:
        """Internal state worth logging (same keys every step)."""
        ...


__all__ = [
    "BIAS_RANGE_V",
    "Actuator",
    "ActuatorParams",
    "Blimp",
    "BlimpParams",
    "DoubleIntegrator",
    "DynamicsParams",
    "Lidar",
    "LidarParams",
    "Plant",
    "Rotor",
    "ServoSequencer",
    "check_start_altitude",
    "default_blimp_params",
    "load_blimp_params",
]
