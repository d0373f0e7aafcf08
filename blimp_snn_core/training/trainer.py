"""Evolve one SNN with CMA-ES to mimic the target controller (paper section II-C).

Template method, after EvoTorch: :meth:`Session.step` does the bookkeeping (pick the
generation's training set, count, test, log, checkpoint) around one ``searcher.step()``,
which reads like the paper (sample, evaluate, rank, update mean, step size, covariance).

Paper settings as defaults: population 50; initial mean uniform within bounds; initial
standard deviation 1/10 of each range (0.1 in normalised genes); one training set drawn at
random per generation; the test loss every ``test_every`` generations, and the controller
kept is the one with the lowest test loss (candidates: the distribution mean and the
generation's best individual). Tests happen on the ``test_every`` grid only, so a run is the
same whatever its length: extending a finished run with ``resume`` equals a longer run.

Reproducibility: every random stream (initial mean, dataset choice, CMA-ES samples) is
derived from ``seed``; torch runs single-threaded; the numba simulator computes each
individual independently. A checkpoint (``checkpoint.npz``, no pickle) holds the searcher
tensors, both generators' states and the best-so-far, so ``resume`` continues
bit-identically: the final controller file equals an uninterrupted run's.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from blimp_snn_core.dataset import Dataset, check_out_folder, read_npz
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.loss import loss_rows
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.population import simulate
from blimp_snn_core.spec import NetSpec
from blimp_snn_core.training.cmaes import (
    STATE_KEYS,
    clip_penalty,
    get_state,
    make_searcher,
    set_state,
)

FULL_COVARIANCE_MAX_DIM = 1000
"""``covariance="auto"``: full covariance up to this many genes, separable above (cost)."""
CMA_STEPS = ("evotorch", "compiled")
"""``TrainConfig.cma_step``: EvoTorch's step (bit for bit) or the compiled one."""


def check_config(cfg: Any, src: str, checks: dict[str, bool]) -> None:
    """Raise ConfigError naming the first field whose check is False (for both configs)."""
    for name, ok in checks.items():
        if not ok:
            raise ConfigError(src, name, f"invalid value {getattr(cfg, name)!r}")


def use_separable(covariance: str, dim: int) -> bool:
    """``auto``: full covariance up to FULL_COVARIANCE_MAX_DIM genes, separable above."""
    if covariance == "auto":
        return dim > FULL_COVARIANCE_MAX_DIM
    return covariance == "separable"


EVOLUTION_PATHS = ("cma_p_sigma", "cma_p_c")
"""Checkpoint arrays that are 0-d before the searcher's first step (EvoTorch starts them
at 0.0) and vectors after it."""

LOG_FIELDS = (
    "generation", "dataset", "train_best", "train_median", "sigma",
    "test_mean", "test_best_individual", "best_test", "elapsed_s",
)  # fmt: skip


def config_diff(saved: dict[str, Any], ident: dict[str, Any],
                added: dict[str, Any]) -> list[str]:
    """The fields where a saved config differs from ``ident``; a field missing from
    ``saved`` because it was added since reads as ``added`` says (see
    :attr:`TrainConfig.ADDED_FIELDS`)."""
    saved = {**added, **saved}
    return sorted(k for k in set(saved) | set(ident) if saved.get(k) != ident.get(k))


@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run (``generations`` may grow on resume)."""

    net: str = "pd"
    hidden: str = "lif"
    connectivity: str = "pair"
    neurons: int = 40
    generations: int = 1000
    popsize: int = 50
    seed: int = 0
    test_every: int = 50
    checkpoint_every: int = 500
    covariance: str = "auto"
    bounds: str = "clip"
    penalty: float = 1.0
    backend: str = "numba"
    precision: str = "float64"
    """Arithmetic of the population simulation: float64 (default; the numpy reference's
    numbers, and replays of the shipped nets bit for bit) or float32 (numba: the LIF/pair
    simulation 1.45-1.85x faster; spike trains and rankings measured in
    docs/benchmarks.md). The loss is computed in float64 either way."""

    cma_step: str = "evotorch"
    """CMA-ES arithmetic after ranking: ``evotorch`` (default; EvoTorch's step bit for bit,
    so the shipped nets' training runs replay exactly) or ``compiled`` (full covariance
    only: the same maths in compiled loops, rounded otherwise; a PD-LIF generation
    measured 1.04-1.13x faster; docs/training.md, "CMA-ES step")."""

    ADDED_FIELDS: ClassVar[dict[str, Any]] = {"precision": "float64", "cma_step": "evotorch"}
    """Fields added after runs were first checkpointed, with the value that reproduces what
    a run saved before then did (a resume or a sweep's skip fills them in; not simply the
    current default, which may have changed since)."""

    def __post_init__(self) -> None:
        src = "training config"
        checks = {
            "covariance": self.covariance in ("auto", "full", "separable"),
            "bounds": self.bounds in ("clip", "resample"),
            "backend": self.backend in ("numba", "torch"),
            "precision": self.precision in ("float64", "float32"),
            "cma_step": self.cma_step in CMA_STEPS,
            "generations": self.generations >= 1,
            "popsize": self.popsize >= 4,
            "seed": self.seed >= 0,  # (numpy's SeedSequence: a traceback for a negative one)
            "test_every": self.test_every >= 1,
            "checkpoint_every": self.checkpoint_every >= 1,
            "penalty": math.isfinite(self.penalty) and self.penalty >= 0,
        }
        check_config(self, src, checks)
        if self.cma_step == "compiled" and self.separable(self.spec().size):
            raise ConfigError(src, "cma_step", f"'compiled' needs a full covariance, and these "
                              f"{self.spec().size} genes get a separable one; use --covariance "
                              "full, a net with 1,000 genes or fewer (LIF, pair), or --cma-step "
                              "evotorch")  # fmt: skip

    def spec(self) -> NetSpec:
        return NetSpec.for_net(self.net, self.hidden, self.connectivity, self.neurons)

    def separable(self, dim: int) -> bool:
        return use_separable(self.covariance, dim)

    def identity(self) -> dict[str, Any]:
        """The fields a resumed run must share with the run it continues."""
        d = dataclasses.asdict(self)
        d.pop("generations")
        return d


class Session:
    """CMA-ES bookkeeping around ``searcher.step()``: the template both trainers share.

    A subclass supplies the problem through four hooks: :meth:`next_case` (draw the
    generation's training case from ``self.pick``; its id goes to the log),
    :meth:`case_loss` (losses of clipped genes on that case), :meth:`test_loss` (on the
    held-out cases) and :meth:`controllers` (the files to write for given genes). The
    rest, testing on the ``test_every`` grid, the best-so-far, the log, checkpoints, exact
    resume and the stop on SIGINT/SIGTERM, is here once.
    """

    def __init__(self, cfg: Any, out: str | Path, dim: int, center: np.ndarray | None,
                 stdev: float) -> None:  # fmt: skip
        """``center`` None: uniform in [0, 1] from the seed's first stream (the paper's)."""
        torch.set_num_threads(1)
        self.cfg, self.out = cfg, Path(out)
        check_out_folder(self.out)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(str(self.out), None, f"cannot create the output folder: "
                              f"{exc.strerror or exc}") from None  # fmt: skip
        s_init, s_pick, s_cma = np.random.SeedSequence(cfg.seed).spawn(3)
        if center is None:
            center = np.random.default_rng(s_init).uniform(0.0, 1.0, dim)
        self.pick = np.random.default_rng(s_pick)
        self.separable = cfg.separable(dim)
        compiled = getattr(cfg, "cma_step", "evotorch") == "compiled"  # (refused if separable)
        self.searcher = make_searcher(
            self._fitness, dim,
            seed=int(s_cma.generate_state(1)[0]), center=center, stdev=stdev,
            popsize=cfg.popsize, separable=self.separable, resample=cfg.bounds == "resample",
            compiled=compiled,
        )  # fmt: skip
        self.generation = 0
        self.best_test = float("inf")
        self.best_genes = np.clip(center, 0.0, 1.0)
        self.best_generation = 0
        self.rows: list[dict[str, Any]] = []
        self._evals: np.ndarray | None = None
        self._stop = False
        self._t0 = time.perf_counter()
        self._elapsed0 = 0.0
        self._owns_checkpoint = False  # True once resumed from it or written by this session
        self.resume_notes: list[str] = []
        """Warnings of the last :meth:`resume` (a damaged log), for the caller to print."""

    loss_label = "loss: MAE (V) + 1 - rho"
    """The y label of the training curve."""

    # -- hooks ------------------------------------------------------------------------
    def identity(self) -> dict[str, Any]:
        """What a resumed run must share with the run it continues."""
        return self.cfg.identity()

    def next_case(self) -> int:
        raise NotImplementedError

    def case_loss(self, genes: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def test_loss(self, genes: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def controllers(self, genes: np.ndarray) -> dict[str, ControllerFile]:
        """File name -> controller file for ``genes`` (called for the best genes)."""
        raise NotImplementedError

    # -- evaluation -------------------------------------------------------------------
    def _fitness(self, genes: np.ndarray) -> np.ndarray:
        x, pen = clip_penalty(genes, self.cfg.penalty)
        self._evals = f = self.case_loss(x) + pen
        return f

    # -- one generation ---------------------------------------------------------------
    def step(self) -> dict[str, Any]:
        k = self.next_case()
        self._evals = None
        self.searcher.step()
        self.generation += 1
        evals = self._evals  # what the searcher stored as the population's evals
        if evals is None or evals.shape != (self.cfg.popsize,):  # (evaluated otherwise)
            evals = self.searcher.population.evals[:, 0].numpy()
        row: dict[str, Any] = {
            "generation": self.generation,
            "dataset": k,
            "train_best": float(evals.min()),
            "train_median": float(np.median(evals)),
            "sigma": float(self.searcher.sigma),
            "test_mean": "",
            "test_best_individual": "",
        }
        if self.generation % self.cfg.test_every == 0:
            mean = np.clip(self.searcher.m.numpy(), 0.0, 1.0)
            best_ind = np.clip(self.searcher.population.values[int(evals.argmin())].numpy(), 0, 1)
            cands = np.stack([mean, best_ind])
            t = self.test_loss(cands)
            row["test_mean"], row["test_best_individual"] = float(t[0]), float(t[1])
            j = int(np.argmin(t))
            if t[j] < self.best_test:
                self.best_test, self.best_genes = float(t[j]), cands[j].copy()
                self.best_generation = self.generation
        row["best_test"] = self.best_test
        row["elapsed_s"] = round(self._elapsed0 + time.perf_counter() - self._t0, 3)
        self.rows.append(row)
        if self.generation % self.cfg.checkpoint_every == 0:
            self.checkpoint()
        return row

    def run(self, progress: bool = True) -> bool:
        """Train to ``cfg.generations``; return True when finished, False if interrupted.

        Ctrl-C (SIGINT) or SIGTERM stops at the end of the current generation, writes a
        checkpoint and the best-so-far controller, and returns False.
        """
        self.check_fresh()
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        bar = Progress(self.cfg.generations, enabled=progress)
        try:
            for s in old:
                signal.signal(s, self._request_stop)
        except ValueError:  # not the main thread (e.g. a Ray worker): no signal handling
            old = {}
        try:
            while self.generation < self.cfg.generations and not self._stop:
                bar.update(self.step())
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            bar.close()
        self.checkpoint()
        self.outputs = self.write_outputs()
        return not self._stop

    def _request_stop(self, signum, frame) -> None:
        self._stop = True

    def check_fresh(self) -> None:
        """Refuse to start a fresh run over another run's checkpoint.

        Why: a fresh run rewrites ``checkpoint.npz``, ``log.csv`` and the controller files
        at its first checkpoint, so a forgotten ``--resume`` would wipe a run of days.
        """
        if not self._owns_checkpoint and self.checkpoint_path.exists():
            raise ConfigError(str(self.checkpoint_path), None, "this folder already holds a "
                              "run: continue it with --resume, or remove the folder or choose "
                              "another --out (a fresh run would overwrite it)")  # fmt: skip

    # -- files ------------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.out / "checkpoint.npz"

    def checkpoint(self) -> Path:
        """Write the full state atomically; the CSV log is rewritten to match it."""
        st = get_state(self.searcher)
        meta = {
            "config": self.identity(),
            "generation": self.generation,
            "best_test": self.best_test,
            "best_generation": self.best_generation,
            "pick_rng": self.pick.bit_generator.state,
            "elapsed_s": self._elapsed0 + time.perf_counter() - self._t0,
        }
        tmp = self.out / "checkpoint.tmp.npz"
        np.savez(tmp, meta=np.array(json.dumps(meta)), best_genes=self.best_genes, **st)
        tmp.replace(self.checkpoint_path)
        self._owns_checkpoint = True
        self._write_log()
        return self.checkpoint_path

    def resume(self) -> list[str]:
        """Continue from ``checkpoint.npz`` in ``out`` (same config except generations).

        Everything is checked before anything changes: a damaged checkpoint is a
        ConfigError naming it and the field, and the session stays as built. Returns
        warnings about ``log.csv`` (also in :attr:`resume_notes`), see :meth:`_resume_log`.
        """
        path = self.checkpoint_path
        src = str(path)
        if not path.exists():
            raise ConfigError(src, None, "no checkpoint to resume from")
        st = read_npz(path, ConfigError)
        meta = _checkpoint_meta(st, src)
        diff = config_diff(meta["config"], self.identity(), getattr(self.cfg, "ADDED_FIELDS", {}))
        if diff:
            raise ConfigError(src, diff[0], "differs from this run's config")
        _check_arrays(st, self._state_template(), src)
        pick = type(self.pick.bit_generator)()
        try:
            pick.state = meta["pick_rng"]
        except (ValueError, TypeError, KeyError, OverflowError) as exc:
            raise ConfigError(src, "meta.pick_rng", f"not a {type(pick).__name__} generator "
                              f"state ({exc})") from None  # fmt: skip
        rows, notes = self._resume_log(meta["generation"])
        try:
            set_state(self.searcher, {k: v for k, v in st.items() if k.startswith("cma_")})
        except (RuntimeError, ValueError, TypeError) as exc:  # (what the checks above missed)
            raise ConfigError(src, None, f"the searcher refuses this state ({exc})") from None
        self.best_genes = st["best_genes"]
        self.generation = meta["generation"]
        self.best_test = float(meta["best_test"])
        self.best_generation = meta["best_generation"]
        self.pick.bit_generator.state = meta["pick_rng"]
        self._elapsed0, self._t0 = float(meta["elapsed_s"]), time.perf_counter()
        self.rows = rows
        self._owns_checkpoint = True
        self.resume_notes = notes
        return notes

    def _state_template(self) -> dict[str, np.ndarray]:
        """Arrays of the shapes and dtypes a checkpoint of this session holds."""
        tpl = {f"cma_{k}": np.asarray(getattr(self.searcher, k)) for k in STATE_KEYS}
        for k in EVOLUTION_PATHS:  # scalar 0 until the first step, then vectors
            tpl[k] = np.zeros_like(tpl["cma_m"])
        tpl["cma_steps"] = np.array(0)
        tpl["cma_rng"] = self.searcher.problem.generator.get_state().numpy()
        tpl["best_genes"] = self.best_genes
        return tpl

    def _resume_log(self, generation: int) -> tuple[list[dict[str, Any]], list[str]]:
        """The log rows up to ``generation`` and warnings about the ones it lacks.

        A cut last row (what a crash mid-write leaves) is dropped. Rows the checkpoint has
        but the log lacks (a missing, emptied or cut log) are warned about, not refused:
        the checkpoint alone determines the run (its continuation is bit-identical either
        way) and the log is its record, so refusing would strand a long run over lost
        history. The warning names the generations, so a user with a copy of the log can
        stop, put it back and resume again before the next checkpoint rewrites it.
        """
        log = self.out / "log.csv"
        rows, notes = _read_log(log)
        rows = [r for r in rows if r["generation"] <= generation]
        have = {r["generation"] for r in rows}
        missing = [g for g in range(1, generation + 1) if g not in have]
        if missing:
            notes.append(f"{log}: lacks generations {_ranges(missing)} of the {generation} in "
                         f"checkpoint.npz; training continues from the checkpoint, but the "
                         f"rewritten log.csv and curve.png will not have them")  # fmt: skip
        return rows, notes

    def _write_log(self) -> None:
        tmp = self.out / "log.csv.tmp"
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            w.writeheader()
            w.writerows(self.rows)
        tmp.replace(self.out / "log.csv")

    def write_outputs(self) -> dict[str, Path]:
        paths = {name: cf.save(self.out / name)
                 for name, cf in self.controllers(self.best_genes).items()}  # fmt: skip
        self._write_log()
        paths["log"] = self.out / "log.csv"
        paths["curve"] = plot_curve(self.rows, self.out / "curve.png", ylabel=self.loss_label,
                                    title=", ".join(sorted(n for n in paths if n != "log")))
        return paths


class Trainer(Session):
    """Imitation (paper section II-C): one net run open loop against the target."""

    def __init__(self, cfg: TrainConfig, data: Dataset, out: str | Path) -> None:
        if data.kind != cfg.net:
            raise ConfigError("dataset", "kind", f"is {data.kind!r}, training a {cfg.net!r} net")
        self.data = data
        self.spec = cfg.spec()
        self._train = data.train[0]
        super().__init__(cfg, out, self.spec.size, None, 0.1)

    def next_case(self) -> int:
        k = int(self.pick.integers(len(self.data.train)))
        self._train = self.data.train[k]
        return k

    def case_loss(self, genes: np.ndarray) -> np.ndarray:
        return self.evaluate(genes, self._train.error, self._train.target)

    def evaluate(self, genes: np.ndarray, error: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Loss (paper eq. 5) of each row of genes run open loop on one error signal."""
        values = self.spec.from_genes(np.atleast_2d(genes))
        dtype = np.float32 if self.cfg.precision == "float32" else np.float64
        out = simulate(self.spec, values, error[None, :], backend=self.cfg.backend,
                       dtype=dtype).output  # fmt: skip
        return loss_rows(out[:, 0, :].astype(np.float64, copy=False), target)  # compiled

    def test_loss(self, genes: np.ndarray) -> np.ndarray:
        """Mean loss over the held-out test sequences."""
        seqs = self.data.test
        return np.mean([self.evaluate(genes, s.error, s.target) for s in seqs], axis=0)

    def controllers(self, genes: np.ndarray) -> dict[str, ControllerFile]:
        return {f"snn_{self.cfg.net}_{self.cfg.hidden}.json": self._controller(genes)}

    def controller(self) -> ControllerFile:
        """The best controller so far (by test loss) with its provenance."""
        return self._controller(self.best_genes)

    def _controller(self, genes: np.ndarray) -> ControllerFile:
        d = self.data
        algorithm = "CMA-ES (evotorch" + (", compiled step)" if self.cfg.cma_step == "compiled"
                                          else ")")  # fmt: skip
        prov = {
            "dataset": {"kind": d.kind, "seed": d.meta.get("seed"), "count": len(d.train),
                        "source": d.meta.get("source", "simulation"),
                        "recipe": d.meta.get("recipe", "paper")},
            "generations": self.generation,
            "best_generation": self.best_generation,
            "seed": self.cfg.seed,
            "test_loss": self.best_test if np.isfinite(self.best_test) else None,  # None: untested
            "loss": "MAE (V) + 1 - pearson, paper eq. (5), mean over the test set",
            "optimizer": {"algorithm": algorithm, "popsize": self.cfg.popsize,
                          "covariance": "separable" if self.separable else "full",
                          "bounds": self.cfg.bounds, "stdev_init": 0.1},
            "config": dataclasses.asdict(self.cfg),
        }  # fmt: skip
        return ControllerFile(d.kind, self.spec, self.spec.from_genes(genes), d.dt, prov)


def _ranges(gens: list[int]) -> str:
    """``[1, 2, 3, 7]`` -> ``"1-3, 7"`` (sorted input)."""
    out: list[str] = []
    start = prev = gens[0]
    for g in [*gens[1:], None]:
        if g is not None and g == prev + 1:
            prev = g
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if g is not None:
            start = prev = g
    return ", ".join(out)


def _read_log(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The rows of ``log.csv`` and warnings; a ConfigError naming the line if corrupt.

    Missing, empty or cut within the header: no rows (the caller reports the gap). A last
    row cut short (no newline, too few fields or a cut number) is dropped with a warning.
    Any other bad row is refused: it is not a crash's trace but an edit, and guessing
    would rewrite the record wrong.
    """
    src = str(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        return [], []
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(src, None, f"cannot read ({exc}); move it aside to resume without "
                          "the record") from None  # fmt: skip
    header = ",".join(LOG_FIELDS)
    lines = text.splitlines()
    if not lines or (len(lines) == 1 and header.startswith(lines[0]) and lines[0] != header):
        return [], []  # empty, or cut within the header
    if lines[0] != header:
        raise ConfigError(src, None, f"line 1: not the header of a training log ({header})")
    rows: list[dict[str, Any]] = []
    notes: list[str] = []
    body = list(csv.reader(lines[1:]))
    for n, values in enumerate(body, start=2):
        last = n == len(body) + 1
        try:
            rows.append(_log_row(values))
        except ValueError as exc:
            if last:
                notes.append(f"{src}: line {n} is cut short ({exc}); dropped it")
                break
            raise ConfigError(src, f"line {n}", f"{exc}; fix the line, or move {path.name} "
                              "aside to resume without the record") from None  # fmt: skip
        if len(rows) > 1 and rows[-1]["generation"] != rows[-2]["generation"] + 1:
            raise ConfigError(src, f"line {n}", f"generation {rows[-1]['generation']} after "
                              f"{rows[-2]['generation']}: not consecutive; move {path.name} "
                              "aside to resume without the record")  # fmt: skip
        if last and not text.endswith(("\n", "\r")):
            rows.pop()  # complete fields but no newline: the row may be cut within a number
            notes.append(f"{src}: line {n} has no line end (cut short?); dropped it")
    return rows, notes


def _log_row(values: list[str]) -> dict[str, Any]:
    """One parsed log row; ValueError says what is wrong with it."""
    if len(values) != len(LOG_FIELDS):
        raise ValueError(f"{len(values)} fields, expected {len(LOG_FIELDS)}")
    out: dict[str, Any] = {}
    for k, v in zip(LOG_FIELDS, values, strict=True):
        if v == "" and k.startswith("test_"):
            out[k] = v
            continue
        try:
            out[k] = int(v) if k in ("generation", "dataset") else float(v)
        except ValueError:
            raise ValueError(f"{k}: {v!r} is not a number") from None
    if out["generation"] < 1:
        raise ValueError(f"generation: {out['generation']} is not >= 1")
    return out


def _number(meta: dict[str, Any], key: str, src: str, *, integer: bool = False,
            low: float = 0.0, allow_inf: bool = False) -> Any:  # fmt: skip
    """``meta[key]``, checked: a (JSON) number >= ``low``; ConfigError naming it if not."""
    v = meta.get(key)
    kinds = (int,) if integer else (int, float)
    if v is None or isinstance(v, bool) or not isinstance(v, kinds):
        what = "an integer" if integer else "a number"
        raise ConfigError(src, f"meta.{key}", f"must be {what}, got {v!r}")
    bad = isinstance(v, float) and (math.isnan(v) or (math.isinf(v) and not allow_inf))
    if bad or v < low:
        raise ConfigError(src, f"meta.{key}", f"out of range: {v!r}")
    return v


def _checkpoint_meta(st: dict[str, np.ndarray], src: str) -> dict[str, Any]:
    """The checkpoint's ``meta`` record, parsed and checked field by field."""
    raw = st.get("meta")
    if raw is None:
        raise ConfigError(src, "meta", "missing (not a training checkpoint?)")
    if raw.dtype.kind != "U" or raw.ndim != 0:
        raise ConfigError(src, "meta", f"must be one JSON string, got {raw.dtype} {raw.shape}")
    try:
        meta = json.loads(str(raw))
    except ValueError as exc:
        raise ConfigError(src, "meta", f"not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ConfigError(src, "meta", "must be a JSON object")
    if not isinstance(meta.get("config"), dict):
        raise ConfigError(src, "meta.config", f"must be a JSON object, got {meta.get('config')!r}")
    if not isinstance(meta.get("pick_rng"), dict):
        raise ConfigError(src, "meta.pick_rng", "missing or not a generator state")
    g = _number(meta, "generation", src, integer=True)
    _number(meta, "best_generation", src, integer=True)
    if meta["best_generation"] > g:
        raise ConfigError(src, "meta.best_generation", f"{meta['best_generation']} is after "
                          f"the checkpoint's generation {g}")  # fmt: skip
    _number(meta, "best_test", src, low=-math.inf, allow_inf=True)
    _number(meta, "elapsed_s", src)
    return meta


def _check_arrays(st: dict[str, np.ndarray], expected: dict[str, Any], src: str) -> None:
    """Each array the searcher and the session need: present, of the expected shape and
    kind, finite; ``cma_sigma`` > 0, ``cma_steps`` >= 0, ``best_genes`` in [0, 1]."""
    for name, want in expected.items():
        want = np.asarray(want)
        a = st.get(name)
        if a is None:
            raise ConfigError(src, name, "missing array")
        if a.shape != want.shape and not (name in EVOLUTION_PATHS and a.shape == ()):
            raise ConfigError(src, name, f"shape {a.shape}, this run needs {want.shape}")
        if want.dtype == np.uint8 and a.dtype != np.uint8:
            raise ConfigError(src, name, f"dtype {a.dtype}, expected uint8")
        kinds = "iu" if want.dtype.kind in "iu" else "f"
        if a.dtype.kind not in kinds:
            raise ConfigError(src, name, f"dtype {a.dtype}, expected {want.dtype}")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise ConfigError(src, name, "contains non-finite values")
    if not float(st["cma_sigma"]) > 0:
        raise ConfigError(src, "cma_sigma", f"must be > 0, got {float(st['cma_sigma'])}")
    if int(st["cma_steps"]) < 0:
        raise ConfigError(src, "cma_steps", f"must be >= 0, got {int(st['cma_steps'])}")
    b = st["best_genes"]
    if b.min() < 0 or b.max() > 1:
        raise ConfigError(src, "best_genes", "outside [0, 1] (the genes are clipped)")


def plot_curve(rows: list[dict[str, Any]], path: Path, title: str = "",
               ylabel: str = Session.loss_label) -> Path:  # fmt: skip
    """Training curve: per-generation best train loss (and its running median), test loss."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    if rows:
        g = np.array([r["generation"] for r in rows])
        tb = np.array([r["train_best"] for r in rows], dtype=float)
        ax.plot(g, tb, color="0.75", lw=0.5, label="train, best of generation")
        w = max(1, len(tb) // 100)
        if w > 1:
            med = np.array([np.median(tb[max(0, i - w) : i + 1]) for i in range(len(tb))])
            ax.plot(g, med, color="0.35", lw=1.2, label=f"train, running median ({w})")
        tested = [r for r in rows if r["test_mean"] != ""]
        if tested:
            gt = [r["generation"] for r in tested]
            ax.plot(gt, [r["test_mean"] for r in tested], "C0.-", ms=3, label="test, mean")
            ax.plot(gt, [r["best_test"] for r in tested], "C3-", lw=1.5, label="test, best so far")
    ax.set_xlabel("generation")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


class Progress:
    """A dependency-free progress line: generation, generations/s, train and test loss."""

    def __init__(self, total: int, enabled: bool = True, stream=sys.stderr) -> None:
        self.total, self.enabled, self.stream = total, enabled, stream
        self.tty = enabled and hasattr(stream, "isatty") and stream.isatty()
        self.t0 = self.last = time.perf_counter()
        self.n0: int | None = None

    def update(self, row: dict[str, Any]) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        g = row["generation"]
        if self.n0 is None:
            self.n0 = g - 1
        if now - self.last < (0.2 if self.tty else 10.0) and g != self.total:
            return
        self.last = now
        rate = (g - self.n0) / max(now - self.t0, 1e-9)
        eta = (self.total - g) / rate if rate > 0 else float("inf")
        test = row["best_test"]
        line = (
            f"gen {g}/{self.total} {100 * g / self.total:5.1f}% | {rate:6.1f} gen/s | "
            f"train {row['train_best']:.4f} | best test {test:.4f} | eta {eta / 60:5.1f} min"
        )
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
