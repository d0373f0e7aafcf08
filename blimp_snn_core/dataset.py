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
import math
import zipfile
import zlib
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
RECIPES = ("behaviour", "paper")
"""``paper``: the paper's sources only. ``behaviour`` (default): part of them plus flights
of randomised blimps (PD) and synthetic held-error sequences; see :func:`build`."""
BEHAVIOUR_SYNTHETIC_FRACTION = 0.6
"""Share of synthetic sequences in a ``behaviour`` dataset (the rest: flights)."""
RANDOM_BLIMP = {"buoyancy_g": (-10.0, 5.0), "mass": (0.7, 1.3), "drag": (0.7, 1.3)}
"""Ranges of the randomised blimps of ``behaviour`` PD flights (factors on the default)."""


class DatasetError(ConfigError):
    """A dataset folder is missing, malformed or inconsistent."""


ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")
"""How a ``.npz`` (a zip archive) starts: with its first member, or empty."""


def read_npz(path: Path, error: type[ConfigError] = DatasetError) -> dict[str, np.ndarray]:
    """Every array of a ``.npz`` archive, or ``error`` naming the file (and the member).

    Why not ``np.load`` alone: a truncated or corrupt archive surfaces as EOFError,
    zipfile.BadZipFile, zlib.error or a misleading "contains pickled data" ValueError
    (numpy falls back to pickle for a file without the zip magic), and a member without
    the .npy header comes back as raw bytes, not an array.
    """
    src = str(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except FileNotFoundError:
        raise error(src, None, "not found") from None
    except OSError as exc:
        raise error(src, None, f"cannot read: {exc.strerror or exc}") from None
    if head not in ZIP_MAGIC:
        what = "empty file" if not head else "not a .npz archive (truncated or corrupt)"
        raise error(src, None, f"cannot read: {what}; rewrite it or restore it from a copy")
    data: dict[str, np.ndarray] = {}
    name = None
    try:
        with np.load(path, allow_pickle=False) as z:
            for name in z.files:
                data[name] = z[name]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise error(src, name, f"cannot read: truncated or corrupt .npz archive "
                    f"({exc})") from None  # fmt: skip
    for name, a in data.items():
        if not isinstance(a, np.ndarray):
            raise error(src, name, "not a numpy array (corrupt archive member)")
    return data


def _check_dt(dt: Any, src: str) -> float:
    """The dataset's control period: exactly the loop's, as controllers.load_net requires.

    Why refuse any other: the targets are the reference PID at its dt (``targets``), and a
    net trained on another period is refused by every loop (``controllers.load_net``), so
    a run on such data would only fail at its end, when the controller file is written.
    """
    loop = REFERENCE_GAINS.dt
    if isinstance(dt, bool) or not isinstance(dt, (int, float)):
        raise DatasetError(src, "dt", f"must be a number of seconds, got {dt!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise DatasetError(src, "dt", f"must be a positive number of seconds, got {dt!r}")
    if abs(dt - loop) > 1e-9:
        raise DatasetError(src, "dt", f"is {dt!r} s, but the nets run at the loop's dt = "
                           f"{loop} s (the targets are the reference PID at {loop} s)")  # fmt: skip
    return float(dt)


def check_out_folder(folder: Path, what: str = "output folder") -> None:
    """Refuse, before any work, a folder path that cannot be created or written into.

    Why up front: building a dataset or training takes minutes to days, and a path that
    is an existing file (or lies under one) would otherwise fail only when writing.
    """
    if folder.exists() and not folder.is_dir():
        raise ConfigError(str(folder), None, f"is a file, not a folder: choose another {what}")
    parent = folder.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise ConfigError(str(folder), None, f"{parent} is a file, so the {what} cannot be "
                          "made there")  # fmt: skip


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
        """Write the folder; a path that cannot be a folder is a DatasetError naming it."""
        folder = Path(folder)
        check_out_folder(folder, "dataset folder")
        try:
            self._save(folder)
        except OSError as exc:
            raise DatasetError(str(folder), None, f"cannot write the dataset: "
                               f"{exc.strerror or exc}") from None  # fmt: skip
        return folder

    def _save(self, folder: Path) -> None:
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
        src = str(mpath)
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise DatasetError(src, "format", f"expected {FORMAT!r}")
        version = meta.get("version", VERSION)
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise DatasetError(src, "version", f"must be a format number (1..{VERSION}), "
                               f"got {version!r}")  # fmt: skip
        if version > VERSION:
            raise DatasetError(src, "version", f"newer than this software ({VERSION})")
        if meta.get("kind") not in KINDS:
            raise DatasetError(src, "kind", f"must be one of {KINDS}")
        if "dt" not in meta:
            raise DatasetError(src, "dt", "missing (the control period, s)")
        dt = _check_dt(meta["dt"], src)
        splits = {}
        for split in ("train", "test"):
            infos = meta.get(split)
            if not isinstance(infos, list):
                raise DatasetError(src, split, "missing list of sequence records")
            for k, info in enumerate(infos):
                if not isinstance(info, dict):
                    raise DatasetError(src, f"{split}[{k}]", f"must be a record (a JSON "
                                       f"object), got {info!r:.40}")  # fmt: skip
            splits[split] = _load_split(folder / f"{split}.npz", infos, src)
        if not splits["train"] or not splits["test"]:
            raise DatasetError(str(folder), None, "needs at least one train and one test sequence")
        rest = {k: v for k, v in meta.items() if k not in ("train", "test")}
        return cls(meta["kind"], dt, splits["train"], splits["test"], rest)


def _load_split(path: Path, infos: list[dict], meta_src: str) -> list[Sequence]:
    """The sequences of one split: exactly the arrays ``infos`` lists, real and finite."""
    data = read_npz(path)
    expected = {f"{a}_{k:03d}" for k in range(len(infos)) for a in ("error", "target")}
    extra = sorted(set(data) - expected)
    if extra:
        raise DatasetError(str(path), extra[0], f"{meta_src} lists {len(infos)} "
                           f"{path.stem} sequences, but the archive holds more arrays "
                           f"({len(data)} for {len(expected)}): the files disagree")  # fmt: skip
    out = []
    for k, info in enumerate(infos):
        name = f"error_{k:03d}"
        e, t = data.get(name), data.get(f"target_{k:03d}")
        if e is None or t is None:
            raise DatasetError(str(path), name, "missing array")
        for field_name, a in ((name, e), (f"target_{k:03d}", t)):
            if a.dtype.kind not in "fiu":
                raise DatasetError(str(path), field_name, f"must be real numbers (float64), "
                                   f"got dtype {a.dtype}")  # fmt: skip
        if e.shape != t.shape or e.ndim != 1 or e.size < 2:
            raise DatasetError(str(path), name, f"bad shapes {e.shape}, {t.shape}")
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(t))):
            raise DatasetError(str(path), name, "contains non-finite values")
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


def random_blimp(rng: np.random.Generator):
    """The default blimp with buoyancy, mass and drag drawn from :data:`RANDOM_BLIMP`."""
    from blimp_snn_core.plants import load_blimp_params

    p = load_blimp_params()
    d = p.dynamics
    fm = float(rng.uniform(*RANDOM_BLIMP["mass"]))
    fd = float(rng.uniform(*RANDOM_BLIMP["drag"]))
    dyn = dataclasses.replace(
        d, net_buoyancy_g=float(rng.uniform(*RANDOM_BLIMP["buoyancy_g"])),
        mass_kg=d.mass_kg * fm, added_mass_kg=d.added_mass_kg * fm,
        drag_linear_n_per_mps=d.drag_linear_n_per_mps * fd,
        drag_quadratic_n_per_mps2=d.drag_quadratic_n_per_mps2 * fd,
    )  # fmt: skip
    return dataclasses.replace(p, dynamics=dyn)


def pd_flights(
    count: int, duration_s: float, seed: int, gains: PIDGains = REFERENCE_GAINS,
    *, randomised: bool = False,
) -> tuple[list[np.ndarray], list[dict]]:  # fmt: skip
    """Error signals of simulated flights of the neutral blimp under semi-random PIDs.

    Each flight: gains x U(0.6, 1.4) each; start at rest at U(0.3, 1.9) m; references
    either random (heights U(0.4, 1.8) m, steps 0.3-1.0 m every 20-35 s; 70 % of flights)
    or the paper's list of heights in a random order held 70 s; lidar and air-current
    noise seeded per flight. ``randomised``: each flight's blimp comes from
    :func:`random_blimp` (buoyancy -10..+5 g, mass and drag x 0.7-1.3) instead of the
    neutral one, and the list references are 0.5/1.5 m alternating (1 m steps both ways).
    """
    from blimp_snn_core.closed_loop import run_closed_loop
    from blimp_snn_core.plants import Blimp, load_blimp_params
    from blimp_snn_core.schedule import random_schedule, step_schedule

    neutral = load_blimp_params(buoyancy="neutral")
    errors, infos = [], []
    for k, ss in enumerate(np.random.SeedSequence(seed).spawn(count)):
        rng = np.random.default_rng(ss)
        params = random_blimp(rng) if randomised else neutral
        f = rng.uniform(*GAIN_SPREAD, size=3)
        g = dataclasses.replace(gains, kp=gains.kp * f[0], ki=gains.ki * f[1], kd=gains.kd * f[2])
        if rng.uniform() < 0.7:
            sched = random_schedule(duration_s, int(rng.integers(2**31)), dt=gains.dt)
            kind = "random"
        else:
            levels = ([0.5, 1.5] if rng.uniform() < 0.5 else [1.5, 0.5]) if randomised else \
                rng.permutation([0.5, 1.0, 1.5]).tolist()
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
                "source": "sim:blimp-randomised" if randomised else "sim:blimp-neutral",
                "net_buoyancy_g": params.dynamics.net_buoyancy_g,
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


def held_errors(
    kind: str, count: int, duration_s: float, seed: int, dt: float = 0.1
) -> tuple[list[np.ndarray], list[dict]]:
    """Synthetic error signals made of segments that ask for the behaviour itself.

    Why: flights under a PID spend most of their time near e = 0 and cross large errors
    only briefly, so a net can score well by copying plateaus and lose the sign or the
    gain of a held error (measured on the previous nets). Each segment lasts U(lo, hi) s
    and is one of: a held error; an error decaying to 0 (tau 1-8 s, the shape after a
    step); a ramp to a new level; zero (the net must return to 0 for PD, hold its level
    for I). Amplitudes are uniform in +-a_max with both signs equally likely; 1 cm
    Gaussian noise on top, as the lidar adds.

    * PD: a_max = 1 m, segments 3-15 s, so held errors up to +-1 m and the derivative of
      decays and ramps are both in the data.
    * I: a_max = 0.4 m (a held 0.4 m error ramps the integral to its clamp in 33 s),
      segments 5-40 s, zero segments twice as likely, so the target ramps for tens of
      seconds, saturates, unwinds and holds levels: a latch cannot fit it.
    """
    a_max, seg_s = (1.0, (3.0, 15.0)) if kind == "pd" else (0.4, (5.0, 40.0))
    shapes = ("held", "decay", "ramp", "zero") if kind == "pd" else (
        "held", "decay", "ramp", "zero", "zero")  # fmt: skip
    n_total = round(duration_s / dt)
    errors, infos = [], []
    for k, ss in enumerate(np.random.SeedSequence(seed).spawn(count)):
        rng = np.random.default_rng(ss)
        e = np.empty(n_total)
        n, level, used = 0, 0.0, []
        while n < n_total:
            m = min(n_total - n, max(1, round(rng.uniform(*seg_s) / dt)))
            shape = str(rng.choice(shapes))
            amp = float(rng.uniform(-a_max, a_max))
            t = np.arange(m) * dt
            if shape == "held":
                seg = np.full(m, amp)
            elif shape == "decay":
                seg = amp * np.exp(-t / rng.uniform(1.0, 8.0))
            elif shape == "ramp":
                # to the new level over the first half of the segment, then held
                seg = level + (amp - level) * np.minimum(1.0, t / max(dt, t[-1] / 2))
            else:
                seg = np.zeros(m)
            e[n : n + m] = seg
            level = float(seg[-1])
            n += m
            used.append(shape)
        e += rng.normal(0.0, 0.01, n_total)
        errors.append(e)
        infos.append({"source": f"synthetic:{kind}-held-errors", "index": k,
                      "segments": used, "a_max_m": a_max})  # fmt: skip
    return errors, infos


def _sources(kind: str, count: int, duration_s: float, seed: int, gains: PIDGains,
             recipe: str) -> tuple[list[np.ndarray], list[dict]]:  # fmt: skip
    if recipe == "paper":
        if kind == "pd":
            return pd_flights(count, duration_s, seed, gains)
        return i_flights(count, round(duration_s / I_STEP_S), seed, gains)
    n_syn = round(count * BEHAVIOUR_SYNTHETIC_FRACTION)
    n_fly = count - n_syn
    fly_seed, syn_seed = (int(s.generate_state(1)[0])
                          for s in np.random.SeedSequence(seed).spawn(2))  # fmt: skip
    if kind == "pd":
        fl = pd_flights(n_fly, duration_s, fly_seed, gains, randomised=True) if n_fly else ([], [])
    else:
        fl = i_flights(n_fly, round(duration_s / I_STEP_S), fly_seed, gains) if n_fly else ([], [])
    sy = held_errors(kind, n_syn, duration_s, syn_seed, gains.dt) if n_syn else ([], [])
    # Interleaved, so any prefix (a smaller --count, one drawn batch) mixes both sources.
    order = np.random.default_rng(seed).permutation(count)
    errs, infos = fl[0] + sy[0], fl[1] + sy[1]
    return [errs[i] for i in order], [infos[i] for i in order]


def build(
    kind: str, count: int = 100, seed: int = 0, gains: PIDGains = REFERENCE_GAINS,
    recipe: str = "behaviour",
) -> Dataset:  # fmt: skip
    """``count`` training sequences and one held-out test sequence, reproducible from ``seed``.

    Train and test come from independent child seeds, so the test set is never a
    training set with a different index.

    ``recipe``: ``paper`` is the paper's data (PD: flights of the neutral blimp under
    semi-random PIDs; I: the double integrator). ``behaviour`` (the default, what the
    shipped nets are trained on) keeps 40 % of such sources (PD flights on randomised
    blimps with 1 m steps both ways, see :func:`pd_flights`) and adds 60 %
    :func:`held_errors`. The test sequence is from the same recipe.
    """
    if kind not in KINDS:
        raise ConfigError("dataset", "kind", f"{kind!r} is not one of {KINDS}")
    if count < 1:
        raise ConfigError("dataset", "count", f"must be >= 1, got {count}")
    if seed < 0:  # (numpy's SeedSequence: "expected non-negative integer", a traceback)
        raise ConfigError("dataset", "seed", f"must be >= 0, got {seed}")
    if recipe not in RECIPES:
        raise ConfigError("dataset", "recipe", f"{recipe!r} is not one of {RECIPES}")
    children = np.random.SeedSequence(seed).spawn(2)
    train_seed, test_seed = (int(s.generate_state(1)[0]) for s in children)
    tr = _sources(kind, count, TRAIN_S[kind], train_seed, gains, recipe)
    if recipe == "paper" or kind == "i":
        te = _sources(kind, 1, TEST_S[kind], test_seed, gains, "paper")
    else:
        te = pd_flights(1, TEST_S[kind], test_seed, gains, randomised=True)
    if recipe == "behaviour":
        # The test set holds both kinds: a flight and a synthetic sequence, joined.
        sy = held_errors(kind, 1, TEST_S[kind], test_seed + 1, gains.dt)
        te = ([np.concatenate([te[0][0], sy[0][0]])], [{"parts": [te[1][0], sy[1][0]]}])
    tg = target_gains(kind, gains)
    meta = {
        "seed": seed,
        "count": count,
        "recipe": recipe,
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
