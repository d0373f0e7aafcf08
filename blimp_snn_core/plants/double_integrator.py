"""Double integrator x'' = g (u + b) of the paper's integral dataset (section II-D).

u is the command in volts and b the bias in volts. The paper writes x'' = u + b with u in
the authors' motor units and b ~ U(-4, 4) in the same units (its PID integral clamp is
+-10 units), so b spans +-4 * 0.33 = +-1.32 V and the default gain g = 1 / 0.33
(m/s^2 per volt) keeps x'' = 1 m/s^2 per motor unit, exactly the paper's model.

The command is held over each sample (zero-order hold), for which the exact update is

    x_{k+1} = x_k + v_k T + a T^2 / 2,   v_{k+1} = v_k + a T,   a = g (u_k + b).
"""

from __future__ import annotations

from blimp_snn_core.units import VOLTS_PER_MOTOR_UNIT, units_to_volts

BIAS_RANGE_V = units_to_volts(4.0)
"""Half-width of the paper's bias distribution U(-4, 4) motor units, in volts."""


class DoubleIntegrator:
    """Plant with the same interface as :class:`~blimp_snn_core.plants.blimp.Blimp`."""

    def __init__(
        self, dt: float = 0.1, gain: float = 1.0 / VOLTS_PER_MOTOR_UNIT, bias_v: float = 0.0
    ) -> None:
        if dt <= 0:
            raise ValueError("dt must be > 0")
        self.dt = float(dt)
        self.gain = float(gain)
        """g, (m/s^2) per volt."""
        self.bias_v = float(bias_v)
        """b, volts; may be changed between steps (the paper redraws it at every setpoint)."""
        self.reset()

    def reset(self, h0: float = 0.0) -> float:
        """Start at rest at x = h0; return the first measurement (the exact state)."""
        self.x = float(h0)
        self.v = 0.0
        return self.x

    def step(self, u: float) -> float:
        """Hold ``u`` (V) for one sample; return the new x (no sensor model)."""
        a = self.gain * (float(u) + self.bias_v)
        dt = self.dt
        self.x += self.v * dt + 0.5 * a * dt * dt
        self.v += a * dt
        return self.x

    @property
    def true_altitude(self) -> float:
        """The state x (measurement and truth coincide)."""
        return self.x

    @property
    def state(self) -> dict[str, float]:
        """Loggable state: velocity and bias."""
        return {"velocity_mps": self.v, "bias_v": self.bias_v}
