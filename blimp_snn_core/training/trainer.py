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
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from blimp_snn_core.dataset import Dataset
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.loss import loss_rows
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.population import simulate
from blimp_snn_core.spec import NetSpec
from blimp_snn_core.training.cmaes import clip_penalty, get_state, make_searcher, set_state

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
            "test_every": self.test_every >= 1,
            "checkpoint_every": self.checkpoint_every >= 1,
            "penalty": self.penalty >= 0,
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
        self.out.mkdir(parents=True, exist_ok=True)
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
        self._write_log()
        return self.checkpoint_path

    def resume(self) -> None:
        """Continue from ``checkpoint.npz`` in ``out`` (same config except generations)."""
        path = self.checkpoint_path
        try:
            with np.load(path, allow_pickle=False) as z:
                st = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise ConfigError(str(path), None, "no checkpoint to resume from") from None
        except (OSError, ValueError) as exc:
            raise ConfigError(str(path), None, f"unreadable checkpoint: {exc}") from None
        meta = json.loads(str(st.pop("meta")))
        diff = config_diff(meta["config"], self.identity(), getattr(self.cfg, "ADDED_FIELDS", {}))
        if diff:
            raise ConfigError(str(path), diff[0], "differs from this run's config")
        self.best_genes = st.pop("best_genes")
        set_state(self.searcher, st)
        self.generation = int(meta["generation"])
        self.best_test = float(meta["best_test"])
        self.best_generation = int(meta["best_generation"])
        self.pick.bit_generator.state = meta["pick_rng"]
        self._elapsed0, self._t0 = float(meta["elapsed_s"]), time.perf_counter()
        rows = _read_log(self.out / "log.csv")
        self.rows = [r for r in rows if r["generation"] <= self.generation]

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


def _read_log(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            out: dict[str, Any] = {}
            for k, v in r.items():
                out[k] = v if v == "" else (int(v) if k in ("generation", "dataset") else float(v))
            rows.append(out)
    return rows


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
