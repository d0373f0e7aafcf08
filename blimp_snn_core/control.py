"""The controller interface shared by PID, SNN and their combinations."""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Controller(Protocol):
    """A discrete-time controller running at a fixed sample time.

    ``step`` takes the control error e = h_ref - h_measured (metres) and returns the
    motor command in volts. ``terms`` holds the latest separate contributions (for
    example ``{"p": .., "i": .., "d": ..}`` or ``{"snn_pd": .., "snn_i": ..}``) so nodes
    and analysis can publish and plot them.
    """

    dt: float

    def reset(self) -> None:
        """Forget all internal state (as at power-up)."""
        ...

    def step(self, error: float) -> float:
        """Advance one sample with control error ``error`` (m); return the command (V)."""
        ...

    @property
    def terms(self) -> dict[str, float]:
        """The contributions that summed to the last command, in volts."""
        ...
