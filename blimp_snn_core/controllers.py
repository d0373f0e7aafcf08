"""The onboard controller path: build the controller a mode names (numpy only).

Modes, as the ROS controller node's ``mode`` parameter takes them:

============ ===================================================================
``pid``      reference PID, paper eq. (4)
``pd``       reference PD (no integral)
``snn_pd``   spiking PD net alone
``pd_snn_i`` classic PD + spiking integral net (the paper's integral experiments)
``snn_full`` spiking PD net + spiking integral net: the paper's final controller
============ ===================================================================

Combined controllers sum their parts and saturate the sum at +-u_max (3.3 V), like
the PID does; the parts themselves are not saturated, so a sum behaves as one
controller. Importing this module loads neither rclpy, torch nor numba (a test checks).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from blimp_snn_core.control import Controller
from blimp_snn_core.errors import ConfigError, ControllerFileError, NoShippedNetError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import PID, REFERENCE_GAINS, PIDGains
from blimp_snn_core.resources import params_dir
from blimp_snn_core.snn import SNN, StackedSNN

MODES: tuple[str, ...] = ("pid", "pd", "snn_pd", "pd_snn_i", "snn_full")
DEFAULT_PD_FILE = "snn_pd_lif.json"
"""Shipped PD net of ``snn_pd``: PD LIF, imitation-trained on the behaviour datasets."""
DEFAULT_I_FILE = "snn_i_iwta.json"
"""Shipped imitation integral net: IWTA-LIF, imitation-trained on the behaviour datasets
(the fallback for an integral slot of a mode without a file of its own)."""
SHIPPED: dict[str, dict[str, str]] = {
    "snn_pd": {"pd": DEFAULT_PD_FILE},
    "pd_snn_i": {"i": "pd_snn_i_rlif.json"},
    "snn_full": {"pd": "snn_full_pd_lif.json", "i": "snn_full_i_rlif.json"},
}
"""The shipped files of each SNN mode, in params/ (docs/training.md says how each was made).

Why ``snn_full`` has a pair of its own: its two nets were evolved together in closed loop
on randomised blimps (``blimp-snn evolve``), so they are one controller; apart they are
not the single nets the other modes use. ``pd_snn_i``'s integral net is the level-coded
design (``blimp-snn design --net i --e-sat 0.3``: conditional integration), flown beside
the classic PD unevolved, which passed every validation case; it too is its own file. Any file
can be flown instead with the controller node's ``pd_file`` / ``i_file`` parameters
(params/paper/ holds the nets trained on the paper's data only).
"""


class SpikingController:
    """An SNN as a :class:`~blimp_snn_core.control.Controller`; its output is one term."""

    def __init__(self, net: SNN, term: str, dt: float = 0.1) -> None:
        self.net, self.term, self.dt = net, term, dt
        self._terms = {term: 0.0}

    def reset(self) -> None:
        self.net.reset()
        self._terms[self.term] = 0.0

    def step(self, error: float) -> float:
        u = self.net.step(error)
        self._terms[self.term] = u
        return u

    @property
    def terms(self) -> dict[str, float]:
        return dict(self._terms)


class StackedController:
    """Spiking nets run as one :class:`~blimp_snn_core.snn.StackedSNN`; one term per net.

    ``step`` returns the nets' sum ``(0.0 + y_0) + y_1``, the value a
    :class:`SumController` of one :class:`SpikingController` per net would add up, bit
    for bit, at about half the numpy calls a tick.
    """

    def __init__(self, nets: list[SNN], terms: list[str], dt: float = 0.1) -> None:
        if len(nets) != len(terms):
            raise ValueError("one term name per net")
        self.net, self.term_names, self.dt = StackedSNN(nets), tuple(terms), dt
        self.step = self.net.step  # the net's step itself: one Python call less a tick

    def reset(self) -> None:
        self.net.reset()

    def step(self, error: float) -> float:  # (shadowed per instance, see __init__)
        return self.net.step(error)

    @property
    def terms(self) -> dict[str, float]:
        return dict(zip(self.term_names, self.net.outputs, strict=True))


class SumController:
    """Parts summed, then saturated at +-u_max; ``terms`` merges the parts' terms."""

    def __init__(self, parts: list[Controller], u_max: float, dt: float = 0.1) -> None:
        self.parts, self.u_max, self.dt = parts, u_max, dt
        # One part (a stacked spiking part): call it straight, no loop over parts.
        self._single = parts[0].step if len(parts) == 1 else None

    def reset(self) -> None:
        for p in self.parts:
            p.reset()

    def step(self, error: float) -> float:
        if self._single is not None:
            total = 0.0 + self._single(error)
            return min(max(total, -self.u_max), self.u_max)
        total = 0.0
        for p in self.parts:
            total += p.step(error)
        return min(max(total, -self.u_max), self.u_max)

    @property
    def terms(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for p in self.parts:
            out.update(p.terms)
        return out


def default_file(kind: str, mode: str | None = None) -> Path:
    """The shipped file of a PD (``"pd"``) or integral (``"i"``) net, for ``mode``.

    Without a mode (or for a mode that does not use that net): the single nets of
    ``snn_pd`` / ``pd_snn_i``.
    """
    name = SHIPPED.get(mode or "", {}).get(kind)
    if name is None:
        name = DEFAULT_PD_FILE if kind == "pd" else DEFAULT_I_FILE
    return params_dir() / name


def load_net(path: str | Path | None, kind: str, dt: float, mode: str | None = None) -> SNN:
    """Load a controller file and check it is the right kind of net for its slot."""
    shipped = not path
    path = default_file(kind, mode) if shipped else Path(path)
    if shipped and not path.exists():
        raise NoShippedNetError(
            str(path), None, f"no trained {kind!r} net is shipped yet; pass a controller file"
        )
    cf = ControllerFile.load(path)
    if cf.net != kind:
        raise ControllerFileError(
            str(path), "net", f"is a {cf.net!r} net, but this slot needs a {kind!r} net"
        )
    if abs(cf.dt - dt) > 1e-9:
        raise ControllerFileError(
            str(path), "dt", f"trained for dt = {cf.dt} s, but the loop runs at dt = {dt} s"
        )
    return cf.build()


def build_controller(
    mode: str,
    *,
    gains: PIDGains = REFERENCE_GAINS,
    pd_file: str | Path | None = None,
    i_file: str | Path | None = None,
) -> Controller:
    """The controller for ``mode``; SNN files default to the shipped ones in params/."""
    if mode not in MODES:
        raise ConfigError("mode", None, f"{mode!r} is not one of {', '.join(MODES)}")
    dt = gains.dt
    if mode == "pid":
        return PID(gains)
    if mode == "pd":
        return PID(gains, use_i=False)
    if mode in ("snn_pd", "snn_full"):  # spiking nets only: one stacked part, fewer calls
        nets, names = [load_net(pd_file, "pd", dt, mode)], ["snn_pd"]
        if mode == "snn_full":
            nets.append(load_net(i_file, "i", dt, mode))
            names.append("snn_i")
        return SumController([StackedController(nets, names, dt)], gains.u_max, dt)
    unsaturated = dataclasses.replace(gains, u_max=1e12)  # the sum saturates, not the parts
    parts: list[Controller] = [
        PID(unsaturated, use_i=False),
        SpikingController(load_net(i_file, "i", dt, mode), "snn_i", dt),
    ]
    return SumController(parts, gains.u_max, dt)
