"""The trained-controller file: portable, versioned JSON (no pickle).

One file holds one network (a PD net or an integral net)::

    {
      "format": "blimp-snn-controller",
      "version": 2,
      "net": "pd",                       # or "i"
      "dt": 0.1,                         # control period the net was trained for, s
      "output_unit": "V",
      "spec": {"hidden": "lif", "connectivity": "pair", "n_enc": 40, "n_hid": 40,
               "bounds": {"enc_w": [-2.0, 2.0], ...}},
      "conventions": {"decoder": ..., "soft_reset": ..., "spike": ...,
                      "threshold_floor": 0.05},  # how the parameters are to be run
      "parameters": {"enc_w": [...], ...},   # nested lists in the spec's shapes
      "provenance": {"dataset": ..., "generations": ..., "seed": ..., "test_loss": ...}
    }

Why ``conventions`` (format 2): the same numbers are a different controller under another
decoder form, reset rule or threshold clamp, so a file states the neuron equations it was
trained with, and a reader that implements others refuses it instead of flying it. Format
1 files did not say; they ran with unclamped thresholds. Loading one is an error naming
the upgrade command (``python -m blimp_snn_core.netfile upgrade OLD NEW``), which writes
format 2 with ``threshold_floor: null``: the same behaviour, stated.

Why JSON: readable by any language and diffable in git; Python writes floats with
``repr`` so values round-trip exactly. Loading validates everything and raises
:class:`~blimp_snn_core.errors.ControllerFileError` naming the file and the field.
"""

from __future__ import annotations

import json
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core import __version__
from blimp_snn_core.errors import ConfigError, ControllerFileError
from blimp_snn_core.inputs import is_finite_number, read_file_text
from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import NET_KINDS, PARAM_TABLE, NetSpec

FORMAT = "blimp-snn-controller"
VERSION = 2
CONVENTIONS: dict[str, str] = {
    "decoder": "y_t = tau_dec * y_{t-1} + W_d . s_t",
    "soft_reset": "v_t = tau_mem * v_{t-1} + i_t - s_{t-1} * theta_{t-1}",
    "spike": "s_t = (v_t > theta_t)",
    "threshold_clamp": "theta_t = max(threshold_floor, theta + tau_th * (theta_{t-1} - "
    "theta) + W_th . s_enc_t); none when threshold_floor is null",
}
"""The equations this software runs, as the file records them (see the module docstring)."""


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
            "spec": {k: v for k, v in self.spec.to_dict().items() if k != "theta_floor"},
            "conventions": {**CONVENTIONS, "threshold_floor": self.spec.theta_floor},
            "parameters": {k: v.tolist() for k, v in self.params.items()},
            "provenance": prov,
        }

    def save(self, path: str | Path) -> Path:
        """Write the file (validated first, so a bad controller is never written)."""
        path = Path(path)
        doc = self.to_dict()
        _validate(doc, str(path))
        tmp = path.with_name(path.name + ".tmp")
        try:
            tmp.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
            tmp.replace(path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)  # no half-written file left beside the target
            raise ControllerFileError(str(path), None, f"cannot write ({exc.strerror})") from None
        return path

    @classmethod
    def load(cls, path: str | Path) -> ControllerFile:
        """Read and validate a controller file."""
        src = str(path)
        try:
            text = read_file_text(path)
        except FileNotFoundError:
            raise ControllerFileError(src, None, "file not found") from None
        except UnicodeDecodeError as exc:
            problem = f"not UTF-8 text (bad byte at offset {exc.start})"
            raise ControllerFileError(src, None, problem) from None
        except OSError as exc:
            raise ControllerFileError(src, None, f"cannot read: {exc.strerror or exc}") from None
        try:
            doc = json.loads(text, parse_constant=_reject_constant)
        except ValueError as exc:
            raise ControllerFileError(src, None, f"not valid JSON ({exc})") from None
        except RecursionError:  # json's decoder recurses once per nested array or object
            raise ControllerFileError(src, None, "not valid JSON (nested too deeply)") from None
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
    if doc["version"] < VERSION:
        raise fail("version", f"{doc['version']} does not record the neuron conventions "
                   "(threshold floor, reset); upgrade it, keeping its behaviour, with "
                   f"`python -m blimp_snn_core.netfile upgrade {src} NEW.json`")  # fmt: skip
    floor = _conventions(doc.get("conventions"), fail)
    if doc["net"] not in NET_KINDS:
        raise fail("net", f"{doc['net']!r} is not one of {NET_KINDS}")
    unit = doc.get("output_unit", "V")  # (every file this package writes says "V")
    if unit != "V":  # a net trained on another scale (the PID's +-10 "motor" units, mV)
        # flew as volts: 3.3x or 1000x the thrust it was trained to ask for
        raise fail("output_unit", f"expected 'V' (the controller's output is volts of motor "
                   f"command), got {reprlib.repr(unit)}")  # fmt: skip
    dt = doc.get("dt", 0.1)
    if not is_finite_number(dt) or not dt > 0:
        raise fail("dt", f"must be a finite number of seconds > 0, got {reprlib.repr(dt)}")
    prov = doc.get("provenance", {})
    if not isinstance(prov, dict):
        raise fail("provenance", "must be a JSON object")
    spec = _spec(doc["spec"], fail, floor)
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
        except OverflowError:  # an integer beyond the float range
            raise fail(fld, "must be an array of finite numbers (a value is too large)") from None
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


def _conventions(c: Any, fail) -> float | None:
    """Check the recorded equations are the ones run here; return the threshold floor."""
    if not isinstance(c, dict):
        raise fail("conventions", "missing or not a JSON object")
    for key, ours in CONVENTIONS.items():
        if c.get(key) != ours:
            raise fail(f"conventions.{key}", f"{c.get(key)!r}: this software runs {ours!r}")
    if "threshold_floor" not in c:
        raise fail("conventions.threshold_floor", "missing (a number, or null for none)")
    floor = c["threshold_floor"]
    if floor is not None and not (is_finite_number(floor) and 0 < floor < 10):
        raise fail("conventions.threshold_floor",
                   f"must be in (0, 10) or null, got {reprlib.repr(floor)}")  # fmt: skip
    return None if floor is None else float(floor)


def _spec(d: Any, fail, floor: float | None) -> NetSpec:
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
        if not (isinstance(lh, list) and len(lh) == 2 and all(is_finite_number(v) for v in lh)):
            problem = f"must be [low, high] of finite numbers, got {reprlib.repr(lh)}"
            raise fail(f"spec.bounds.{name}", problem)
        clean[name] = (float(lh[0]), float(lh[1]))
    try:
        return NetSpec(d["hidden"], d["connectivity"], d["n_enc"], d["n_hid"], clean, floor)
    except ConfigError as exc:
        raise fail(f"spec.{exc.field}" if exc.field else "spec", exc.problem) from None


def upgrade(src: str | Path, dst: str | Path) -> Path:
    """Rewrite a format-1 file as format 2 with the behaviour it had: no threshold floor."""
    try:
        doc = json.loads(Path(src).read_text(), parse_constant=_reject_constant)
    except (OSError, ValueError) as exc:
        raise ControllerFileError(str(src), None, f"cannot read: {exc}") from None
    except RecursionError:
        raise ControllerFileError(str(src), None, "not valid JSON (nested too deeply)") from None
    if not isinstance(doc, dict) or doc.get("version") != 1:
        raise ControllerFileError(str(src), "version", "only format 1 files need an upgrade")
    doc["version"] = VERSION
    doc["conventions"] = {**CONVENTIONS, "threshold_floor": None}
    cf = _validate(doc, str(src))
    cf.provenance = {**cf.provenance, "upgraded_from": "format 1 (unclamped thresholds)"}
    return cf.save(dst)


def main(argv: list[str] | None = None) -> int:
    """``python -m blimp_snn_core.netfile upgrade OLD.json NEW.json``."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3 or args[0] != "upgrade":
        print("usage: python -m blimp_snn_core.netfile upgrade OLD.json NEW.json",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        print(upgrade(args[1], args[2]))
    except ControllerFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
