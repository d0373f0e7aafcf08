"""Training data for the SNNs: error signals and the target controller's response to them.

Two separate steps, so real flight logs slot in later:

1. *where the error comes from*: :func:`pd_flights` (closed-loop flights of the simulated,
   neutrally buoyant blimp under semi-randomly tuned PIDs) and :func:`i_flights` (the
   paper's double integrator x'' = u + b under PID, b redrawn at every setpoint); an MCAP
   reader can provide recorded flights the same way.
2. *error signal -> target*: :func:`targets`, the reference controller applied open loop
   to the recorded error (paper section II-C).

Target choices (documented in docs/training.md):

* PD target: Kp e + Kd (e_k - e_{k-2}) / (2T), the reference gains, saturated to +-3.3 V.
  The two-sample derivative is the authors' (it halves setpoint kicks and sensor-noise
  gain), and the saturation bounds the remaining one-tick kicks (a 0.5 m setpoint step
  gives 11.5 V unsaturated) to what the motor could ever receive, so MAE is not spent on
  spikes no controller can act on.
* I target: the integral term Ki sum T e with the PID's clamp (+-3.3 V).

On-disk format (a folder): ``meta.json`` (kind, dt, seeds, gains, plant constants,
per-sequence provenance, format version) and ``train.npz`` / ``test.npz`` holding arrays
``error_000``, ``target_000``, ... (float64, metres and volts). No pickle.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core import __version__
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.pid import PID, REFERENCE_GAINS, PIDGains, pid_terms

FORMAT = "blimp-snn-dataset"
VERSION = 1
KINDS = ("pd", "i")

TRAIN_S = {"pd": 115.0, "i": 250.0}
"""Training sequence length: the authors' 115 s files; I: 5 steps of 50 s (paper II-D)."""
TEST_S = {"pd": 500.0, "i": 500.0}
"""Held-out test sequence: the paper's 500 s PD test set; I: 10 steps of 50 s."""
GAIN_SPREAD = (0.6, 1.4)
"""Semi-random tuning: each PID gain of a PD-dataset flight is the reference x U(0.6, 1.4)."""
I_STEP_S = 50.0
I_HEIGHTS_M = (0.4, 1.8)


class DatasetError(ConfigError):
    """A dataset folder is missing, malformed or inconsistent."""


@dataclass
class Sequence:
    """One error signal (m) and the target controller's output for it (V)."""

    error: np.ndarray
    target: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class Dataset:
    """Training and test sequences of one kind (``"pd"`` or ``"i"``) with provenance."""

    kind: str
    dt: float
    train: list[Sequence]
    test: list[Sequence]
    meta: dict[str, Any] = field(default_factory=dict)

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for split in ("train", "test"):
            seqs = getattr(self, split)
            arrays = {}
            for k, s in enumerate(seqs):
                arrays[f"error_{k:03d}"] = np.asarray(s.error, np.float64)
                arrays[f"target_{k:03d}"] = np.asarray(s.target, np.float64)
            np.savez_compressed(folder / f"{split}.npz", **arrays)
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "kind": self.kind,
            "dt": self.dt,
            "units": {"error": "m", "target": "V"},
            "software": f"blimp-snn {__version__}",
            **self.meta,
            "train": [s.info for s in self.train],
            "test": [s.info for s in self.test],
        }
        (folder / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> Dataset:
        folder = Path(folder)
        mpath = folder / "meta.json"
        try:
            meta = json.loads(mpath.read_text())
        except FileNotFoundError:
            raise DatasetError(str(mpath), None, "not found (is this a dataset folder?)") from None
        except (OSError, ValueError) as exc:
            raise DatasetError(str(mpath), None, f"cannot read: {exc}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise DatasetError(str(mpath), "format", f"expected {FORMAT!r}")
        if meta.get("version", 0) > VERSION:
            raise DatasetError(str(mpath), "version", f"newer than this software ({VERSION})")
        if meta.get("kind") not in KINDS:
            raise DatasetError(str(mpath), "kind", f"must be one of {KINDS}")
        splits = {}
        for split in ("train", "test"):
            infos = meta.get(split)
            if not isinstance(infos, list):
                raise DatasetError(str(mpath), split, "missing list of sequence records")
            splits[split] = _load_split(folder / f"{split}.npz", infos)
        if not splits["train"] or not splits["test"]:
            raise DatasetError(str(folder), None, "needs at least one train and one test sequence")
        rest = {k: v for k, v in meta.items() if k not in ("train", "test")}
        return cls(meta["kind"], float(meta["dt"]), splits["train"], splits["test"], rest)


def _load_split(path: Path, infos: list) -> list[Sequence]:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DatasetError(str(path), None, "not found") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(str(path), None, f"cannot read: {exc}") from None
    out = []
    for k, info in enumerate(infos):
        e, t = data.get(f"error_{k:03d}"), data.get(f"target_{k:03d}")
        if e is None or t is None:
            raise DatasetError(str(path), f"error_{k:03d}", "missing array")
        if e.shape != t.shape or e.ndim != 1 or e.size < 2:
            raise DatasetError(str(path), f"error_{k:03d}", f"bad shapes {e.shape}, {t.shape}")
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(t))):
            raise DatasetError(str(path), f"error_{k:03d}", "contains non-finite values")
        out.append(Sequence(e.astype(np.float64), t.astype(np.float64), dict(info)))
    return out


def target_gains(kind: str, gains: PIDGains = REFERENCE_GAINS) -> PIDGains:
    """Gains of the target controller: the two-sample derivative for PD (see module doc)."""
    return dataclasses.replace(gains, derivative_window=2) if kind == "pd" else gains


def targets(kind: str, error: np.ndarray, gains: PIDGains = REFERENCE_GAINS) -> np.ndarray:
    """The target controller applied open loop to a recorded error signal (V)."""
    g = target_gains(kind, gains)
    if kind == "pd":
        t = pid_terms(error, g, use_i=False)
        return np.clip(t["p"] + t["d"], -g.u_max, g.u_max)
    if kind == "i":
        return pid_terms(error, g, use_p=False, use_d=False)["i"]
    raise ConfigError("dataset", "kind", f"{kind!r} is not one of {KINDS}")


def from_errors(
    kind: str, errors: list[np.ndarray], infos: list[dict], gains: PIDGains = REFERENCE_GAINS
) -> list[Sequence]:
    """Sequences from recorded error signals (simulated or flown)."""
    return [
        Sequence(np.asarray(e, np.float64), targets(kind, e, gains), i)
        for e, i in zip(errors, infos, strict=True)
    ]


def pd_flights(
    count: int, duration_s: float, seed: int, gains: PIDGains = REFERENCE_GAINS
) -> tuple[list[np.ndarray], list[dict]]:
    """Error signals of simulated flights of the neutral blimp under semi-random PIDs.

    Each flight: gains x U(0.6, 1.4) each; start at rest at U(0.3, 1.9) m; references
    either random (heights U(0.4, 1.8) m, steps 0.3-1.0 m every 20-35 s; 70 % of flights)
    or the paper's list of heights in a random order held 70 s; lidar and air-current
    noise seeded per flight.
    """
    from blimp_snn_core.closed_loop import run_closed_loop
    from blimp_snn_core.plants import Blimp, load_blimp_params
    from blimp_snn_core.schedule import random_schedule, step_schedule

    params = load_blimp_params(buoyancy="neutral")
    errors, infos = [], []
    for k, ss in enumerate(np.random.SeedSequence(seed).spawn(count)):
        rng = np.random.default_rng(ss)
        f = rng.uniform(*GAIN_SPREAD, size=3)
        g = dataclasses.replace(gains, kp=gains.kp * f[0], ki=gains.ki * f[1], kd=gains.kd * f[2])
        if rng.uniform() < 0.7:
            sched = random_schedule(duration_s, int(rng.integers(2**31)), dt=gains.dt)
            kind = "random"
        else:
            levels = rng.permutation([0.5, 1.0, 1.5]).tolist()
            n = int(np.ceil(duration_s / 70.0))
            levels = (levels * n)[:n]
            sched = step_schedule(levels, 70.0, dt=gains.dt)
            n_ticks = round(duration_s / gains.dt)
            sched = dataclasses.replace(sched, reference=sched.reference[:n_ticks])
            kind = "list"
        h0 = float(rng.uniform(0.3, 1.9))
        plant = Blimp(params, dt=gains.dt, seed=int(rng.integers(2**31)))
        res = run_closed_loop(PID(g), plant, sched, h0=h0)
        errors.append(res.error)
        infos.append(
            {
                "source": "sim:blimp-neutral",
                "index": k,
                "gains_v": {"kp": g.kp, "ki": g.ki, "kd": g.kd},
                "schedule": kind,
                "levels_m": [float(x) for x in sched.levels],
                "h0_m": h0,
            }
        )
    return errors, infos


def i_flights(
    count: int, n_steps: int, seed: int, gains: PIDGains = REFERENCE_GAINS
) -> tuple[list[np.ndarray], list[dict]]:
    """Error signals of the double integrator x'' = g (u + b) under the reference PID.

    b ~ U(-1.32, 1.32) V (the paper's U(-4, 4) motor units) is redrawn at every setpoint
    step; setpoints U(0.4, 1.8) m held 50 s; the run starts at rest at the first one.
    The reference gains are used as they are: on this plant they already give a
    well-damped loop, the paper's "PD gains adjusted to align the dynamics" leaves the
    adjustment unstated.
    """
    from blimp_snn_core.plants import BIAS_RANGE_V, DoubleIntegrator

    per = round(I_STEP_S / gains.dt)
    errors, infos = [], []
    for k, ss in enumerate(np.random.SeedSequence(seed).spawn(count)):
        rng = np.random.default_rng(ss)
        levels = rng.uniform(*I_HEIGHTS_M, size=n_steps)
        biases = rng.uniform(-BIAS_RANGE_V, BIAS_RANGE_V, size=n_steps)
        plant, pid = DoubleIntegrator(dt=gains.dt), PID(gains)
        y = plant.reset(float(levels[0]))
        err = np.empty(per * n_steps)
        for j in range(n_steps):
            plant.bias_v = float(biases[j])
            ref = float(levels[j])
            for n in range(j * per, (j + 1) * per):
                e = ref - y
                err[n] = e
                y = plant.step(pid.step(e))
        errors.append(err)
        infos.append(
            {
                "source": "sim:double-integrator",
                "index": k,
                "levels_m": levels.tolist(),
                "bias_v": biases.tolist(),
            }
        )
    return errors, infos


def build(
    kind: str, count: int = 100, seed: int = 0, gains: PIDGains = REFERENCE_GAINS
) -> Dataset:
    """``count`` training sequences and one held-out test sequence, reproducible from ``seed``.

    Train and test come from independent child seeds, so the test set is never a
    training set with a different index.
    """
    if kind not in KINDS:
        raise ConfigError("dataset", "kind", f"{kind!r} is not one of {KINDS}")
    if count < 1:
        raise ConfigError("dataset", "count", f"must be >= 1, got {count}")
    children = np.random.SeedSequence(seed).spawn(2)
    train_seed, test_seed = (int(s.generate_state(1)[0]) for s in children)
    if kind == "pd":
        tr = pd_flights(count, TRAIN_S["pd"], train_seed, gains)
        te = pd_flights(1, TEST_S["pd"], test_seed, gains)
    else:
        tr = i_flights(count, round(TRAIN_S["i"] / I_STEP_S), train_seed, gains)
        te = i_flights(1, round(TEST_S["i"] / I_STEP_S), test_seed, gains)
    tg = target_gains(kind, gains)
    meta = {
        "seed": seed,
        "count": count,
        "target": {
            "controller": "PD" if kind == "pd" else "I",
            "gains_v": {"kp": tg.kp, "ki": tg.ki, "kd": tg.kd},
            "derivative_window": tg.derivative_window,
            "u_max_v": tg.u_max,
            "i_clamp_v": tg.i_clamp,
        },
        "plant": _plant_meta(kind),
    }
    train, test = from_errors(kind, *tr, gains), from_errors(kind, *te, gains)
    return Dataset(kind, gains.dt, train, test, meta)


def _plant_meta(kind: str) -> dict[str, Any]:
    if kind == "i":
        from blimp_snn_core.plants import BIAS_RANGE_V

        return {"model": "double integrator x'' = g (u + b)", "gain_mps2_per_v": 1 / 0.33,
                "bias_range_v": BIAS_RANGE_V, "step_s": I_STEP_S}  # fmt: skip
    from blimp_snn_core.plants import load_blimp_params

    params = load_blimp_params(buoyancy="neutral")
    return {"model": "blimp (neutral)", **dataclasses.asdict(params)}
