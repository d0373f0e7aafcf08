"""Closed-loop evolution: CMA-ES on how the spiking controller *flies*, not on imitation.

Why (beyond the paper): imitation scores a net open loop on recorded errors against the
PID's output, so it rewards copying the target where the data are, and nothing checks
what the net does in the loop, on a blimp it never saw. Here every individual flies K
randomised blimps per generation (:func:`~blimp_snn_core.training.fitness.sample_flights`:
buoyancy -10..+5 g, mass and drag +-30 %, lidar noise 1-3 cm, servo reversal 0.3-1.0 s,
0-1 extra samples of delay, air currents; 0.3-1.0 m steps both ways) in the batched
closed-loop simulator, and the cost is
:func:`~blimp_snn_core.training.fitness.fitness` (tracking, steady state, overshoot,
chatter, contact; mean blended with the worst flight), in metres.

Choices:

* *Warm start* from the imitation nets (``--pd-file``, ``--i-file``): imitation already
  finds nets that are a PD and an integrator open loop; evolving from scratch in closed
  loop would have to discover both from a cost that is flat almost everywhere (a random
  net sits on the floor). The initial step size is small (``stdev`` 0.02 of each range):
  the search refines the imitation solution rather than leaving it.
* *Joint genome* (mode ``snn_full``): the PD net's and the integral net's genes in one
  vector, because the loop's quality depends on how the two parts fit together (the
  integrator's speed must suit the PD's damping). ``pd_snn_i`` evolves the integral net
  beside the classic PD, ``snn_pd`` the PD net alone. No classic term is ever added to an
  SNN mode's output: the controller stays the nets.
* *Separable covariance* (d ~ 2,400 genes for LIF + IWTA-LIF): a full one costs d^2
  memory and O(d^2) per generation for little gain this close to the start.
* *Common random numbers*: each generation draws one set of K flights (its seed logged in
  the ``dataset`` column) that every individual flies, so rankings compare controllers,
  not luck; a fresh draw every generation keeps the search from fitting one set.
* *Selection*: as in imitation, the mean and the generation's best are tested every
  ``test_every`` generations on a fixed, held-out set of ``test_flights`` flights, and the
  controller kept is the one with the lowest test cost.

Reproducibility and resume are those of :class:`~blimp_snn_core.training.trainer.Session`.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.training.fitness import FitnessWeights, evaluate, sample_flights
from blimp_snn_core.training.trainer import FULL_COVARIANCE_MAX_DIM, Session

EVOLVED_NETS = {"snn_full": ("pd", "i"), "pd_snn_i": ("i",), "snn_pd": ("pd",)}
"""The nets each mode evolves, in genome order."""
TEST_SEED = 1_000_003
"""Second seed word of the held-out test flights (never a generation's draw)."""


@dataclass(frozen=True)
class EvolveConfig:
    """Everything that determines an evolution run (``generations`` may grow on resume)."""

    mode: str = "snn_full"
    pd_file: str = ""
    i_file: str = ""
    generations: int = 500
    popsize: int = 50
    blimps: int = 8
    flight_s: float = 120.0
    test_flights: int = 16
    seed: int = 0
    stdev: float = 0.02
    test_every: int = 25
    checkpoint_every: int = 50
    covariance: str = "auto"
    bounds: str = "clip"
    penalty: float = 1.0

    def __post_init__(self) -> None:
        src = "evolution config"
        checks = {
            "mode": self.mode in EVOLVED_NETS,
            "covariance": self.covariance in ("auto", "full", "separable"),
            "bounds": self.bounds in ("clip", "resample"),
            "generations": self.generations >= 1,
            "popsize": self.popsize >= 4,
            "blimps": self.blimps >= 1,
            "flight_s": self.flight_s >= 10.0,
            "test_flights": self.test_flights >= 1,
            "stdev": 0 < self.stdev <= 0.5,
            "test_every": self.test_every >= 1,
            "checkpoint_every": self.checkpoint_every >= 1,
            "penalty": self.penalty >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(src, name, f"invalid value {getattr(self, name)!r}")
        for kind in EVOLVED_NETS[self.mode]:
            if not getattr(self, f"{kind}_file"):
                raise ConfigError(src, f"{kind}_file", f"mode {self.mode} evolves the {kind!r} "
                                  "net: give its imitation-trained file as the start")  # fmt: skip

    def separable(self, dim: int) -> bool:
        if self.covariance == "auto":
            return dim > FULL_COVARIANCE_MAX_DIM
        return self.covariance == "separable"


class ClosedLoopTrainer(Session):
    """Evolve the mode's nets, warm-started from their files, on randomised blimps."""

    loss_label = "closed-loop cost, m (training.fitness)"

    def __init__(self, cfg: EvolveConfig, out: str | Path,
                 weights: FitnessWeights | None = None) -> None:  # fmt: skip
        self.weights = weights if weights is not None else FitnessWeights()
        self.start: dict[str, ControllerFile] = {}
        for kind in EVOLVED_NETS[cfg.mode]:
            path = getattr(cfg, f"{kind}_file")
            cf = ControllerFile.load(path)
            if cf.net != kind:
                raise ConfigError(path, "net", f"is a {cf.net!r} net, the {kind!r} slot needs "
                                  f"a {kind!r} net")  # fmt: skip
            self.start[kind] = cf
        self.kinds = EVOLVED_NETS[cfg.mode]
        self.slices: dict[str, slice] = {}
        at = 0
        for kind in self.kinds:
            n = self.start[kind].spec.size
            self.slices[kind] = slice(at, at + n)
            at += n
        starts = [self.start[k].spec.to_genes(self.start[k].values) for k in self.kinds]
        center = np.clip(np.concatenate(starts), 0.0, 1.0)
        self.test_set = sample_flights((cfg.seed, TEST_SEED), cfg.test_flights, cfg.flight_s)
        self._flights = self.test_set
        super().__init__(cfg, out, at, center, cfg.stdev)

    def identity(self) -> dict[str, Any]:
        """Config (less generations) and a digest of the start nets: what resume checks."""
        d = dataclasses.asdict(self.cfg)
        d.pop("generations")
        h = hashlib.sha256()
        for k in self.kinds:
            h.update(np.ascontiguousarray(self.start[k].values).tobytes())
        d["start_sha256"] = h.hexdigest()
        d["weights"] = dataclasses.asdict(self.weights)
        return d

    # -- hooks ------------------------------------------------------------------------
    def next_case(self) -> int:
        case = int(self.pick.integers(2**31))
        self._flights = sample_flights((self.cfg.seed, case), self.cfg.blimps, self.cfg.flight_s)
        return case

    def nets(self, genes: np.ndarray) -> dict[str, tuple[Any, np.ndarray]]:
        """(spec, values (P, size)) per evolved net for rows of genes."""
        g = np.atleast_2d(genes)
        return {k: (self.start[k].spec, self.start[k].spec.from_genes(g[:, self.slices[k]]))
                for k in self.kinds}  # fmt: skip

    def _cost(self, genes: np.ndarray, flights) -> np.ndarray:
        nets = self.nets(genes)
        return evaluate(self.cfg.mode, flights, pd=nets.get("pd"), i=nets.get("i"),
                        weights=self.weights)  # fmt: skip

    def case_loss(self, genes: np.ndarray) -> np.ndarray:
        return self._cost(genes, self._flights)

    def test_loss(self, genes: np.ndarray) -> np.ndarray:
        return self._cost(genes, self.test_set)

    def controllers(self, genes: np.ndarray) -> dict[str, ControllerFile]:
        out = {}
        for kind, (spec, values) in self.nets(genes).items():
            cf0 = self.start[kind]
            prov = {
                "method": "closed-loop evolution (blimp_snn_core.training.evolve), "
                          "warm-started from imitation",
                "mode": self.cfg.mode,
                "start": {"file": getattr(self.cfg, f"{kind}_file"),
                          "provenance": cf0.provenance},
                "generations": self.generation,
                "best_generation": self.best_generation,
                "seed": self.cfg.seed,
                "test_cost_m": self.best_test,
                "test_loss": self.best_test,
                "fitness": {"definition": "blimp_snn_core.training.fitness.fitness",
                            "weights": dataclasses.asdict(self.weights),
                            "flights_per_generation": self.cfg.blimps,
                            "flight_s": self.cfg.flight_s,
                            "test_flights": self.cfg.test_flights},
                "optimizer": {"algorithm": "CMA-ES (evotorch)", "popsize": self.cfg.popsize,
                              "covariance": "separable" if self.separable else "full",
                              "bounds": self.cfg.bounds, "stdev_init": self.cfg.stdev},
            }  # fmt: skip
            name = f"snn_{kind}_{spec.hidden}.json"
            out[name] = ControllerFile(kind, spec, values[0], cf0.dt, prov)
        return out

    def controller_files(self) -> dict[str, ControllerFile]:
        """The best controllers so far (by test cost)."""
        return self.controllers(self.best_genes)


# -- command line -------------------------------------------------------------------------
def add_evolve(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=tuple(EVOLVED_NETS), default="snn_full")
    p.add_argument("--pd-file", default="", help="imitation-trained PD net to start from")
    p.add_argument("--i-file", default="", help="imitation-trained integral net to start from")
    p.add_argument("--generations", type=int, default=500)
    p.add_argument("--popsize", type=int, default=50)
    p.add_argument("--blimps", type=int, default=8, help="randomised flights per generation")
    p.add_argument("--flight-s", type=float, default=120.0, help="length of each flight, s")
    p.add_argument("--test-flights", type=int, default=16)
    p.add_argument("--stdev", type=float, default=0.02, help="initial step, fraction of range")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--test-every", type=int, default=25)
    p.add_argument("--checkpoint-every", type=int, default=50)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    p.add_argument("--quiet", action="store_true")


def run_evolve(args: argparse.Namespace) -> int:
    cfg = EvolveConfig(
        mode=args.mode, pd_file=args.pd_file, i_file=args.i_file,
        generations=args.generations, popsize=args.popsize, blimps=args.blimps,
        flight_s=args.flight_s, test_flights=args.test_flights, seed=args.seed,
        stdev=args.stdev, test_every=args.test_every, checkpoint_every=args.checkpoint_every,
    )  # fmt: skip
    tr = ClosedLoopTrainer(cfg, args.out)
    if args.resume:
        tr.resume()
        print(f"resumed at generation {tr.generation}", file=sys.stderr)
    finished = tr.run(progress=not args.quiet)
    print(f"{'finished' if finished else 'interrupted'} at generation {tr.generation}: "
          f"best test cost {tr.best_test:.4f} m (generation {tr.best_generation})")  # fmt: skip
    for name, path in tr.write_outputs().items():
        print(f"  {name}: {path}")
    return 0 if finished else 130


def main(argv: list[str] | None = None) -> int:
    """``python -m blimp_snn_core.training.evolve ...`` (also ``blimp-snn evolve``)."""
    p = argparse.ArgumentParser(prog="blimp-snn evolve", description=__doc__.splitlines()[0])
    add_evolve(p)
    args = p.parse_args(argv)
    try:
        return run_evolve(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
