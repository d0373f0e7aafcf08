"""The SNN parameter table with its bounds, as data in one place.

A network is described by a :class:`NetSpec` (hidden type, connectivity, layer sizes,
bound overrides). The spec maps one flat vector of parameter values to named arrays and
back, and maps genes in [0, 1] to values within bounds (``x = low + g * (high - low)``),
which is how the optimiser sees the problem.

Paper table (N = neurons in a layer), with the choices this port makes where the paper
leaves them open:

======== ============== ===================== ========== =========================
layer    name           shape                 bounds     note
======== ============== ===================== ========== =========================
encoding ``enc_w``      n_enc/2               [-2, 2]    one weight per *pair*:
                                                         neuron 2k gets +w, 2k+1 -w
encoding ``enc_b``      n_enc/2               [-1, 1]    bias shared by the pair
encoding ``enc_tau_mem`` n_enc                [0, 1]
encoding ``enc_theta``  n_enc                 [0, 10]
hidden   ``hid_w``      (n_hid, 2) pair /     [-2, 2]    pair: hidden 2k and 2k+1
                        (n_hid, n_enc) full              read encoding pair k
hidden   ``hid_tau_syn`` n_hid                [0, 1]
hidden   ``hid_tau_mem`` n_hid                [0, 1]
hidden   ``hid_theta``  n_hid                 [0, 10]    base threshold
hidden   ``hid_w_rec``  (n_hid, n_hid)        [-1, 1]    R-LIF, R-IWTA-LIF only
hidden   ``hid_tau_th`` n_hid                 [0, 1]     IWTA-LIF, R-IWTA-LIF only
hidden   ``hid_w_th``   (n_hid, n_enc)        [-1, 1]    IWTA-LIF, R-IWTA-LIF only
decoder  ``dec_w``      n_hid                 [-1, 1]
decoder  ``dec_tau_mem`` 1                    [0, 1]     integral net: [0, 0.3]
======== ============== ===================== ========== =========================

Why pairs share weight magnitude and bias but not tau/theta: the paper states "paired
neurons with shared bias and flipped weight sign" and its table lists tau_mem and theta
with size N, so those stay per neuron. The "pair" hidden connectivity (2N weights) is
the paper's table; "full" is the authors' code's alternative.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Literal

import numpy as np

from blimp_snn_core.errors import ConfigError

HiddenType = Literal["lif", "iwta", "rlif", "riwta"]
Connectivity = Literal["pair", "full"]
NetKind = Literal["pd", "i"]

HIDDEN_TYPES: tuple[str, ...] = ("lif", "iwta", "rlif", "riwta")
CONNECTIVITIES: tuple[str, ...] = ("pair", "full")
NET_KINDS: tuple[str, ...] = ("pd", "i")

HIDDEN_NAMES = {"lif": "LIF", "iwta": "IWTA-LIF", "rlif": "R-LIF", "riwta": "R-IWTA-LIF"}
"""The paper's names of the hidden types (tables and messages)."""
RECURRENT = frozenset({"rlif", "riwta"})
"""Hidden types with recurrent weights W^r."""
ADAPTIVE = frozenset({"iwta", "riwta"})
"""Hidden types with input-weighted threshold adaptation (W^th, tau^th)."""

# name: (low, high, description). Shapes depend on the spec, see NetSpec._shape.
PARAM_TABLE: MappingProxyType[str, tuple[float, float, str]] = MappingProxyType(
    {
        "enc_w": (-2.0, 2.0, "encoding input weight per pair (+w, -w)"),
        "enc_b": (-1.0, 1.0, "encoding bias shared by a pair"),
        "enc_tau_mem": (0.0, 1.0, "encoding membrane decay"),
        "enc_theta": (0.0, 10.0, "encoding threshold"),
        "hid_w": (-2.0, 2.0, "encoding -> hidden weights"),
        "hid_tau_syn": (0.0, 1.0, "hidden synaptic decay"),
        "hid_tau_mem": (0.0, 1.0, "hidden membrane decay"),
        "hid_theta": (0.0, 10.0, "hidden base threshold"),
        "hid_w_rec": (-1.0, 1.0, "hidden recurrent weights W^r"),
        "hid_tau_th": (0.0, 1.0, "hidden threshold decay tau^th"),
        "hid_w_th": (-1.0, 1.0, "encoding -> hidden threshold weights W^th"),
        "dec_w": (-1.0, 1.0, "decoder weights"),
        "dec_tau_mem": (0.0, 1.0, "decoder leak"),
    }
)

THETA_FLOOR: float = 0.05
"""Lowest threshold any neuron may have, base or adapted (volts of membrane potential).

Why a floor above 0: with theta = 0 a neuron fires whenever its decaying membrane is
positive at all, so its spikes depend on float underflow (a PD-LIF net with one theta = 0
differed by 0.59 V between float32 and float64); with theta < 0 (reached by IWTA
adaptation) it fires every tick and its soft reset pushes v up, a runaway no input can
stop. 0.05 is 0.5 % of the threshold range, far above float32 resolution of membrane
values (~1e-7 relative) and below the smallest useful encoder current (|W^e| e at
e = 5 cm with |W^e| >= 1). Base thresholds are bounded to [THETA_FLOOR, 10]; the adaptive
threshold is clamped after each update, th_t = max(THETA_FLOOR, theta + tau_th (th_{t-1} -
theta) + W^th s_t), so it provably never falls below the floor.
"""

INTEGRAL_DECODER_BOUNDS: tuple[float, float] = (0.0, 0.3)
"""Decoder decay bound for the integral net, so integration happens in the hidden layer."""


@dataclass(frozen=True)
class ParamBlock:
    """One named parameter array inside the flat vector."""

    name: str
    shape: tuple[int, ...]
    low: float
    high: float
    start: int

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def stop(self) -> int:
        return self.start + self.size


@dataclass(frozen=True)
class NetSpec:
    """Structure of one SNN controller: hidden type, connectivity, sizes and bounds."""

    hidden: str = "lif"
    connectivity: str = "pair"
    n_enc: int = 40
    n_hid: int = 40
    bounds: MappingProxyType[str, tuple[float, float]] = field(
        default_factory=lambda: MappingProxyType({})
    )
    theta_floor: float | None = THETA_FLOOR
    """Threshold floor (see :data:`THETA_FLOOR`); None = the unclamped convention of
    controller files older than format 2 (kept only to run such nets as they were)."""

    def __post_init__(self) -> None:
        src = "network spec"
        if self.theta_floor is not None and not (
            isinstance(self.theta_floor, int | float) and 0.0 < self.theta_floor < 10.0
        ):
            raise ConfigError(src, "theta_floor", f"must be in (0, 10) or None, got "
                              f"{self.theta_floor!r}")  # fmt: skip
        if self.hidden not in HIDDEN_TYPES:
            raise ConfigError(src, "hidden", f"{self.hidden!r} is not one of {HIDDEN_TYPES}")
        if self.connectivity not in CONNECTIVITIES:
            raise ConfigError(
                src, "connectivity", f"{self.connectivity!r} is not one of {CONNECTIVITIES}"
            )
        for name, n in (("n_enc", self.n_enc), ("n_hid", self.n_hid)):
            if not isinstance(n, int) or n < 2 or n % 2:
                raise ConfigError(src, name, f"must be an even integer >= 2, got {n!r}")
        if self.connectivity == "pair" and self.n_enc != self.n_hid:
            raise ConfigError(
                src,
                "n_hid",
                f"pair connectivity needs n_hid == n_enc, got {self.n_hid} and {self.n_enc}",
            )
        overrides = {}
        for name, lh in dict(self.bounds).items():
            if name not in PARAM_TABLE:
                raise ConfigError(src, f"bounds.{name}", "unknown parameter name")
            lo, hi = (float(v) for v in lh)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ConfigError(src, f"bounds.{name}", f"need finite low < high, got {lh}")
            if (lo, hi) != self._default_bounds(name):
                overrides[name] = (lo, hi)
        # Only bounds that differ from the table are kept, so equal specs compare equal.
        object.__setattr__(self, "bounds", MappingProxyType(overrides))
        object.__setattr__(self, "_blocks", self._build_blocks())

    @classmethod
    def for_net(
        cls, kind: str, hidden: str = "lif", connectivity: str = "pair", n: int = 40
    ) -> NetSpec:
        """The spec the paper uses for a PD net (``"pd"``) or integral net (``"i"``)."""
        if kind not in NET_KINDS:
            raise ConfigError("network spec", "kind", f"{kind!r} is not one of {NET_KINDS}")
        bounds = {"dec_tau_mem": INTEGRAL_DECODER_BOUNDS} if kind == "i" else {}
        return cls(hidden, connectivity, n, n, MappingProxyType(bounds))

    @property
    def recurrent(self) -> bool:
        return self.hidden in RECURRENT

    @property
    def adaptive(self) -> bool:
        return self.hidden in ADAPTIVE

    def _shape(self, name: str) -> tuple[int, ...] | None:
        """Shape of a parameter array, or None when this hidden type lacks it."""
        ne, nh = self.n_enc, self.n_hid
        shapes: dict[str, tuple[int, ...] | None] = {
            "enc_w": (ne // 2,),
            "enc_b": (ne // 2,),
            "enc_tau_mem": (ne,),
            "enc_theta": (ne,),
            "hid_w": (nh, 2) if self.connectivity == "pair" else (nh, ne),
            "hid_tau_syn": (nh,),
            "hid_tau_mem": (nh,),
            "hid_theta": (nh,),
            "hid_w_rec": (nh, nh) if self.recurrent else None,
            "hid_tau_th": (nh,) if self.adaptive else None,
            "hid_w_th": (nh, ne) if self.adaptive else None,
            "dec_w": (nh,),
            "dec_tau_mem": (1,),
        }
        return shapes[name]

    def _default_bounds(self, name: str) -> tuple[float, float]:
        """The table's bounds, thresholds raised to the floor."""
        lo, hi = PARAM_TABLE[name][:2]
        if name in ("enc_theta", "hid_theta") and self.theta_floor is not None:
            lo = max(lo, self.theta_floor)
        return (lo, hi)

    def _build_blocks(self) -> tuple[ParamBlock, ...]:
        blocks, start = [], 0
        for name, (lo, hi, _) in PARAM_TABLE.items():
            shape = self._shape(name)
            if shape is None:
                continue
            lo, hi = self.bounds.get(name, self._default_bounds(name))
            if name in ("enc_theta", "hid_theta") and self.theta_floor is not None:
                lo = max(lo, self.theta_floor)
            blocks.append(ParamBlock(name, shape, float(lo), float(hi), start))
            start += blocks[-1].size
        return tuple(blocks)

    @property
    def blocks(self) -> tuple[ParamBlock, ...]:
        """The parameter arrays in flat-vector order."""
        return self._blocks  # type: ignore[attr-defined]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.blocks)

    def block(self, name: str) -> ParamBlock:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(f"{name!r} is not a parameter of a {self.hidden} net")

    @property
    def size(self) -> int:
        """Number of genes (length of the flat vector)."""
        return self.blocks[-1].stop

    @cached_property
    def low(self) -> np.ndarray:
        """Lower bound of every element of the flat vector (computed once: the spec is frozen)."""
        lo = np.concatenate([np.full(b.size, b.low) for b in self.blocks])
        lo.flags.writeable = False
        return lo

    @cached_property
    def high(self) -> np.ndarray:
        """Upper bound of every element of the flat vector (computed once)."""
        hi = np.concatenate([np.full(b.size, b.high) for b in self.blocks])
        hi.flags.writeable = False
        return hi

    def from_genes(self, genes: np.ndarray) -> np.ndarray:
        """Map genes in [0, 1] to parameter values within bounds (any leading batch dims)."""
        lo, hi = self.low, self.high
        return lo + np.asarray(genes, dtype=np.float64) * (hi - lo)

    def to_genes(self, values: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`from_genes`."""
        lo, hi = self.low, self.high
        return (np.asarray(values, dtype=np.float64) - lo) / (hi - lo)

    def unflatten(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Split a flat vector ``(..., size)`` into named arrays ``(..., *shape)`` (views)."""
        x = np.asarray(x)
        if x.shape[-1] != self.size:
            raise ValueError(f"expected a vector of {self.size} values, got {x.shape[-1]}")
        lead = x.shape[:-1]
        return {b.name: x[..., b.start : b.stop].reshape(lead + b.shape) for b in self.blocks}

    def flatten(self, params: dict[str, np.ndarray]) -> np.ndarray:
        """Join named arrays (with matching leading batch dims) into one flat vector."""
        parts = []
        lead: tuple[int, ...] | None = None
        for b in self.blocks:
            a = np.asarray(params[b.name], dtype=np.float64)
            n_lead = a.ndim - len(b.shape)
            if n_lead < 0 or a.shape[n_lead:] != b.shape:
                raise ValueError(f"{b.name}: expected shape (...,{b.shape}), got {a.shape}")
            lead = a.shape[:n_lead] if lead is None else lead
            parts.append(a.reshape(lead + (b.size,)))
        return np.concatenate(parts, axis=-1)

    def random(self, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
        """Values drawn uniformly within bounds: the paper's initial CMA-ES mean."""
        shape = (self.size,) if count is None else (count, self.size)
        return self.from_genes(rng.uniform(size=shape))

    def to_dict(self) -> dict:
        """JSON-ready description (used by the controller file)."""
        return {
            "hidden": self.hidden,
            "connectivity": self.connectivity,
            "n_enc": self.n_enc,
            "n_hid": self.n_hid,
            "bounds": {b.name: [b.low, b.high] for b in self.blocks},
            "theta_floor": self.theta_floor,
        }

    @property
    def floor_value(self) -> float:
        """The clamp as a number for the kernels: -inf when there is no floor."""
        return -np.inf if self.theta_floor is None else float(self.theta_floor)


def dense(spec: NetSpec, params: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Expand named parameters into the dense arrays every simulator uses.

    Works on single networks and on populations (leading batch dims). Returns per-neuron
    encoding weights and biases (pairs expanded with the sign flip), the hidden weight
    matrix ``w_h`` of shape (..., n_hid, n_enc) (block diagonal for pair connectivity),
    and, for every hidden type, ``w_rec`` (zeros when not recurrent) and ``w_th``/
    ``tau_th`` (zeros when not adaptive: the threshold then stays at its base exactly), and
    ``th_floor`` (the adaptive threshold's clamp, -inf for none) per individual.
    """
    ne, nh = spec.n_enc, spec.n_hid
    lead = np.asarray(params["enc_w"]).shape[:-1]
    sign = np.tile([1.0, -1.0], ne // 2)
    out = {
        "enc_w": np.repeat(params["enc_w"], 2, axis=-1) * sign,
        "enc_b": np.repeat(params["enc_b"], 2, axis=-1),
        "enc_tau": np.array(params["enc_tau_mem"], dtype=np.float64),
        "enc_theta": np.array(params["enc_theta"], dtype=np.float64),
        "hid_tau_syn": np.array(params["hid_tau_syn"], dtype=np.float64),
        "hid_tau": np.array(params["hid_tau_mem"], dtype=np.float64),
        "hid_theta": np.array(params["hid_theta"], dtype=np.float64),
        "dec_w": np.array(params["dec_w"], dtype=np.float64),
        "dec_tau": np.array(params["dec_tau_mem"], dtype=np.float64)[..., 0],
        "th_floor": np.full(lead, spec.floor_value),
    }
    if spec.connectivity == "pair":
        w_h = np.zeros(lead + (nh, ne))
        rows, reads = np.arange(nh), pair_blocks(nh)
        w_h[..., rows, reads[:, 0]] = params["hid_w"][..., 0]
        w_h[..., rows, reads[:, 1]] = params["hid_w"][..., 1]
    else:
        w_h = np.array(params["hid_w"], dtype=np.float64)
    out["w_h"] = w_h
    out["w_rec"] = (
        np.array(params["hid_w_rec"], dtype=np.float64)
        if spec.recurrent
        else np.zeros(lead + (nh, nh))
    )
    if spec.adaptive:
        out["tau_th"] = np.array(params["hid_tau_th"], dtype=np.float64)
        out["w_th"] = np.array(params["hid_w_th"], dtype=np.float64)
    else:
        out["tau_th"] = np.zeros(lead + (nh,))
        out["w_th"] = np.zeros(lead + (nh, ne))
    return out


def pair_blocks(n: int) -> np.ndarray:
    """The wiring of pair connectivity, (n, 2): row k lists the two partners of neuron k.

    Hidden neuron k reads encoding neurons ``2 (k // 2)`` and ``2 (k // 2) + 1``; the 2x2
    blocks are symmetric, so row j equally lists the hidden neurons encoding neuron j feeds.
    """
    first = 2 * (np.arange(n) // 2)
    return np.stack([first, first + 1], axis=1)
