"""The trained-controller file: portable, versioned JSON (no pickle).

One file holds one network (a PD net or an integral net)::

    {
      "format": "blimp-snn-controller",
      "version": 1,
      "net": "pd",                       # or "i"
      "dt": 0.1,                         # control period the net was trained for, s
      "output_unit": "V",
      "spec": {"hidden": "lif", "connectivity": "pair", "n_enc": 40, "n_hid": 40,
               "bounds": {"enc_w": [-2.0, 2.0], ...}},
      "parameters": {"enc_w": [...], ...},   # nested lists in the spec's shapes
      "provenance": {"dataset": ..., "generations": ..., "seed": ..., "test_loss": ...}
    }

Why JSON: readable by any language and diffable in git; Python writes floats with
``repr`` so values round-trip exactly. Loading validates everything and raises
:class:`~blimp_snn_core.errors.ControllerFileError` naming the file and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core import __version__
from blimp_snn_core.errors import ConfigError, ControllerFileError
from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import NET_KINDS, PARAM_TABLE, NetSpec

FORMAT = "blimp-snn-controller"
VERSION = 1


@dataclass
class ControllerFile:
    """A trained network: its structure, flat parameter values and where they came from."""

    net: str
    spec: NetSpec
    values: np.ndarray
    dt: float = 0.1
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def params(self) -> dict[str, np.ndarray]:
        return self.spec.unflatten(self.values)

    def build(self) -> SNN:
        """A fresh numpy network with these parameters."""
        return SNN(self.spec, self.params)

    def to_dict(self) -> dict[str, Any]:
        prov = {"software": f"blimp-snn {__version__}", **self.provenance}
        return {
            "format": FORMAT,
            "version": VERSION,
            "net": self.net,
            "dt": float(self.dt),
            "output_unit": "V",
            "spec": self.spec.to_dict(),
            "parameters": {k: v.tolist() for k, v in self.params.items()},
            "provenance": prov,
        }

    def save(self, path: str | Path) -> Path:
        """Write the file (validated first, so a bad controller is never written)."""
        path = Path(path)
        doc = self.to_dict()
        _validate(doc, str(path))
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ControllerFile:
        """Read and validate a controller file."""
        src = str(path)
        try:
            text = Path(path).read_text()
        except FileNotFoundError:
            raise ControllerFileError(src, None, "file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ControllerFileError(src, None, f"cannot read: {exc}") from None
        try:
            doc = json.loads(text, parse_constant=_reject_constant)
        except ValueError as exc:
            raise ControllerFileError(src, None, f"not valid JSON ({exc})") from None
        return _validate(doc, src)


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name}")


def _validate(doc: Any, src: str) -> ControllerFile:
    def fail(fld: str | None, problem: str) -> ControllerFileError:
        return ControllerFileError(src, fld, problem)

    if not isinstance(doc, dict):
        raise fail(None, "top level must be a JSON object")
    for key in ("format", "version", "net", "spec", "parameters"):
        if key not in doc:
            raise fail(key, "missing")
    if doc["format"] != FORMAT:
        raise fail("format", f"expected {FORMAT!r}, got {doc['format']!r}")
    if not isinstance(doc["version"], int) or doc["version"] < 1:
        raise fail("version", f"expected a positive integer, got {doc['version']!r}")
    if doc["version"] > VERSION:
        raise fail("version", f"{doc['version']} is newer than this software reads ({VERSION})")
    if doc["net"] not in NET_KINDS:
        raise fail("net", f"{doc['net']!r} is not one of {NET_KINDS}")
    dt = doc.get("dt", 0.1)
    if not _is_number(dt) or not (dt > 0 and math.isfinite(dt)):
        raise fail("dt", f"must be a positive number of seconds, got {dt!r}")
    prov = doc.get("provenance", {})
    if not isinstance(prov, dict):
        raise fail("provenance", "must be a JSON object")
    spec = _spec(doc["spec"], fail)
    params = doc["parameters"]
    if not isinstance(params, dict):
        raise fail("parameters", "must be a JSON object of arrays")
    unknown = sorted(set(params) - set(spec.names))
    if unknown:
        raise fail(f"parameters.{unknown[0]}", f"not a parameter of a {spec.hidden} net")
    arrays: dict[str, np.ndarray] = {}
    for b in spec.blocks:
        fld = f"parameters.{b.name}"
        if b.name not in params:
            raise fail(fld, "missing")
        try:
            a = np.asarray(params[b.name], dtype=np.float64)
        except (TypeError, ValueError):
            raise fail(fld, "must be an array of numbers") from None
        if a.shape != b.shape:
            raise fail(fld, f"shape {a.shape}, expected {b.shape}")
        if not np.all(np.isfinite(a)):
            raise fail(fld, f"non-finite value at index {np.argwhere(~np.isfinite(a))[0].tolist()}")
        bad = (a < b.low) | (a > b.high)
        if bad.any():
            idx = np.argwhere(bad)[0]
            raise fail(
                fld,
                f"value {a[tuple(idx)]!r} at index {idx.tolist()} outside bounds "
                f"[{b.low}, {b.high}]",
            )
        arrays[b.name] = a
    return ControllerFile(doc["net"], spec, spec.flatten(arrays), float(dt), dict(prov))


def _spec(d: Any, fail) -> NetSpec:
    if not isinstance(d, dict):
        raise fail("spec", "must be a JSON object")
    for key in ("hidden", "connectivity", "n_enc", "n_hid"):
        if key not in d:
            raise fail(f"spec.{key}", "missing")
    bounds = d.get("bounds", {})
    if not isinstance(bounds, dict):
        raise fail("spec.bounds", "must be a JSON object")
    clean = {}
    for name, lh in bounds.items():
        if name not in PARAM_TABLE:
            raise fail(f"spec.bounds.{name}", "unknown parameter name")
        if not (isinstance(lh, list) and len(lh) == 2 and all(_is_number(v) for v in lh)):
            raise fail(f"spec.bounds.{name}", f"must be [low, high], got {lh!r}")
        clean[name] = (float(lh[0]), float(lh[1]))
    try:
        return NetSpec(d["hidden"], d["connectivity"], d["n_enc"], d["n_hid"], clean)
    except ConfigError as exc:
        raise fail(f"spec.{exc.field}" if exc.field else "spec", exc.problem) from None


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)
