"""``blimp-snn dataset``, ``blimp-snn train`` and ``blimp-snn sweep``.

Registered in :data:`blimp_snn_core.cli.SUBCOMMANDS`; heavy imports (torch, numba,
evotorch, ray) happen inside the ``run_*`` functions only.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.spec import CONNECTIVITIES, HIDDEN_TYPES, NET_KINDS

if TYPE_CHECKING:
    from blimp_snn_core.training.trainer import Session


def _csv(choices: tuple[str, ...]):
    def parse(text: str) -> list[str]:
        items = [x.strip() for x in text.split(",") if x.strip()]
        bad = [x for x in items if x not in choices]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"expected a comma list of {', '.join(choices)}")
        return items

    return parse


def add_dataset(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "source", choices=(*NET_KINDS, "from-mcap"),
        help="pd: simulated blimp flights; i: double integrator; from-mcap: recorded flights",
    )  # fmt: skip
    p.add_argument(
        "runs", nargs="*", type=Path, metavar="RUN.mcap",
        help="from-mcap: recorded flights; with several, the last is the test set",
    )  # fmt: skip
    p.set_defaults(trailing="runs")  # (files after the options are runs too: cli.main)
    p.add_argument("--count", type=int, default=100, help="training sequences (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="dataset folder to write")
    p.add_argument(
        "--kind", choices=NET_KINDS, default="pd",
        help="from-mcap: target of the dataset (default pd, as the paper's flight data)",
    )  # fmt: skip
    p.add_argument(
        "--segment", type=float, default=115.0,
        help="from-mcap: training sequence length, s (default 115, the authors' files)",
    )  # fmt: skip
    p.add_argument(
        "--test-fraction", type=float, default=0.2,
        help="from-mcap with one flight: the held-out end of it (default 0.2)",
    )  # fmt: skip
    p.add_argument("--namespace", default="", help="from-mcap: the runs' ROS namespace")
    p.add_argument(
        "--recipe", choices=("behaviour", "paper"), default="behaviour",
        help="pd/i: behaviour (default: flights + held-error sequences) or the paper's data",
    )  # fmt: skip


def run_dataset(args: argparse.Namespace) -> int:
    from blimp_snn_core.dataset import build, check_out_folder

    check_out_folder(args.out, "--out dataset folder")  # before minutes of simulation
    if args.source == "from-mcap":
        from blimp_snn_core.records.flights import dataset_from_flights

        ds, notes = dataset_from_flights(
            args.runs, kind=args.kind, segment_s=args.segment,
            test_fraction=args.test_fraction, namespace=args.namespace,
        )  # fmt: skip
        for note in notes:
            print(f"note: {note}")
    elif args.runs:
        raise ConfigError("dataset", None, f"{args.source} builds from simulation; "
                          "recorded flights go with `dataset from-mcap RUN.mcap ...`")  # fmt: skip
    else:
        ds = build(args.source, args.count, args.seed, recipe=args.recipe)
    ds.save(args.out)
    n_tr = sum(s.error.size for s in ds.train)
    print(
        f"wrote {args.out}: {len(ds.train)} training sequences ({n_tr * ds.dt:.0f} s), "
        f"{len(ds.test)} test sequence ({sum(s.error.size for s in ds.test) * ds.dt:.0f} s)"
    )
    return 0


def _add_training(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connectivity", choices=CONNECTIVITIES, default="pair")
    p.add_argument("--generations", type=int, default=1000)
    p.add_argument("--popsize", type=int, default=50)
    p.add_argument("--test-every", type=int, default=50, help="test loss interval, generations")
    p.add_argument("--checkpoint-every", type=int, default=500, help="generations")
    p.add_argument(
        "--covariance", choices=("auto", "full", "separable"), default="auto",
        help="auto: full up to 1000 genes, separable above",
    )  # fmt: skip
    p.add_argument(
        "--bounds", choices=("clip", "resample"), default="clip",
        help="clip + penalty, or coordinate-wise resampling (separable only)",
    )  # fmt: skip
    p.add_argument("--backend", choices=("numba", "torch"), default="numba")
    p.add_argument(
        "--precision", choices=("float64", "float32"), default="float64",
        help="simulation arithmetic: float64 (the reference's numbers) or float32 (faster; "
             "docs/benchmarks.md); the loss is float64 either way",
    )  # fmt: skip
    p.add_argument(
        "--cma-step", choices=("evotorch", "compiled"), default="evotorch",
        help="CMA-ES arithmetic: evotorch (EvoTorch's step bit for bit) or compiled (the same "
             "maths rounded otherwise, faster; full covariance only; docs/training.md)",
    )  # fmt: skip
    p.add_argument(
        "--data", type=Path, default=None,
        help="dataset folder (sweep: a folder with pd/ and i/); default: build one",
    )  # fmt: skip
    p.add_argument("--data-seed", type=int, default=0, help="seed of the built dataset")


def add_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("--net", choices=NET_KINDS, required=True)
    p.add_argument("--hidden", choices=HIDDEN_TYPES, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    _add_training(p)


def _dataset(kind: str, folder: Path | None, seed: int):
    from blimp_snn_core.dataset import Dataset, build

    if folder is not None:
        ds = Dataset.load(folder)
        if ds.kind != kind:
            raise ConfigError(str(folder), "kind", f"is a {ds.kind!r} dataset, need {kind!r}")
        return ds
    return build(kind, 100, seed)


def _config(args: argparse.Namespace, net: str, hidden: str, seed: int):
    from blimp_snn_core.training.trainer import TrainConfig

    return TrainConfig(
        net=net, hidden=hidden, connectivity=args.connectivity, generations=args.generations,
        popsize=args.popsize, seed=seed, test_every=args.test_every,
        checkpoint_every=args.checkpoint_every, covariance=args.covariance, bounds=args.bounds,
        backend=args.backend, precision=args.precision, cma_step=args.cma_step,
    )  # fmt: skip


def run_train(args: argparse.Namespace) -> int:
    from blimp_snn_core.training.trainer import Trainer

    cfg = _config(args, args.net, args.hidden, args.seed)
    trainer = Trainer(cfg, _dataset(args.net, args.data, args.data_seed), args.out)
    _resume_or_check(trainer, args.resume)
    finished = trainer.run(progress=not args.quiet)
    t = trainer.controller().provenance["test_loss"]
    best = "untested (fewer generations than --test-every)" if t is None else \
        f"best test loss {t:.4f} (generation {trainer.best_generation})"  # fmt: skip
    print(f"{'finished' if finished else 'interrupted'} at generation {trainer.generation}: "
          f"{best}")  # fmt: skip
    for name, path in trainer.outputs.items():
        print(f"  {name}: {path}")
    return 0 if finished else 130


def _resume_or_check(session: Session, resume: bool) -> None:
    """``--resume``: continue and print the log's warnings; without: refuse an OUT that
    holds a run (Session.check_fresh), before any generation is spent."""
    if not resume:
        session.check_fresh()
        return
    for note in session.resume():
        print(f"warning: {note}", file=sys.stderr)
    print(f"resumed at generation {session.generation}", file=sys.stderr)


def add_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("--net", type=_csv(NET_KINDS), default=list(NET_KINDS))
    p.add_argument("--hidden", type=_csv(HIDDEN_TYPES), default=list(HIDDEN_TYPES))
    p.add_argument("--seeds", type=int, default=30, help="seeds 0..N-1 per combination")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--address", default=None, help="Ray cluster address (default: local Ray)")
    p.add_argument("--num-cpus", type=int, default=None, help="local Ray CPUs (default: all)")
    _add_training(p)


def run_sweep(args: argparse.Namespace) -> int:
    from blimp_snn_core.dataset import check_out_folder
    from blimp_snn_core.training.sweep import run_sweep as sweep

    check_out_folder(args.out, "--out sweep folder")  # before any dataset is built
    if args.seeds < 1:  # (a sweep of no runs started Ray, ran nothing and exited 0)
        raise ConfigError("--seeds", None, f"must be >= 1, got {args.seeds}")

    configs = [  # first: a config refused (say, --cma-step compiled for a separable net)
        _config(args, net, hidden, seed)  # stops the sweep before any dataset is built
        for net in args.net
        for hidden in args.hidden
        for seed in range(args.seeds)
    ]
    data_dirs = {}
    for net in args.net:
        folder = (args.data if args.data is not None else args.out / "data") / net
        if not (folder / "meta.json").exists():
            _dataset(net, None, args.data_seed).save(folder)
        data_dirs[net] = folder
    results = sweep(configs, data_dirs, args.out, address=args.address, num_cpus=args.num_cpus)
    print((args.out / "summary.md").read_text(), end="")
    unfinished = [r for r in results if not r["finished"]]
    return 0 if not unfinished else 130


def add_evolve(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("snn_full", "pd_snn_i", "snn_pd"), default="snn_full")
    p.add_argument("--pd-file", default="", help="imitation-trained PD net to start from")
    p.add_argument("--i-file", default="", help="imitation-trained integral net to start from")
    p.add_argument("--generations", type=int, default=500)
    p.add_argument("--popsize", type=int, default=50)
    p.add_argument("--blimps", type=int, default=8, help="randomised flights per generation")
    p.add_argument("--flight-s", type=float, default=180.0, help="length of each flight, s")
    p.add_argument("--hold-s", type=float, nargs=2, default=(15.0, 50.0), metavar=("MIN", "MAX"),
                   help="setpoint hold range, s")  # fmt: skip
    p.add_argument("--test-flights", type=int, default=16)
    p.add_argument("--stdev", type=float, default=0.02, help="initial step, fraction of range")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--test-every", type=int, default=25)
    p.add_argument("--checkpoint-every", type=int, default=50)
    p.add_argument("--pd-data", default="", help="PD imitation dataset folder (identity term)")
    p.add_argument("--i-data", default="", help="integral imitation dataset folder")
    p.add_argument("--imitation-weight", type=float, default=0.0,
                   help="m of cost per V of imitation loss; 0 = closed loop only")  # fmt: skip
    p.add_argument("--behaviour-weight", type=float, default=1.0,
                   help="m of cost per V of the nets' identity cost (training.probes); 0 = off")
    p.add_argument("--pd-odd", type=float, default=0.0,
                   help="weight of the PD held map's odd-symmetry hinge inside the identity "
                   "cost (training.probes.pd_odd_cost); 0 = off")
    p.add_argument("--freeze", default="", choices=("", "pd", "i"),
                   help="a net that flies but does not evolve")  # fmt: skip
    p.add_argument("--takeoff", type=float, default=0.0,
                   help="fraction of the flights that start on the floor and take off")
    p.add_argument("--buoyancy-g", type=float, nargs=2, default=(-10.0, 5.0),
                   metavar=("MIN", "MAX"), help="range of the randomised blimps' net buoyancy, "
                   "gf (default -10 5)")
    p.add_argument("--extra-delay", type=int, nargs=2, default=(0, 1),
                   metavar=("MIN", "MAX"),
                   help="range of the randomised blimps' extra lidar delay, samples "
                   "(default 0 1; at most 5)")
    p.add_argument("--step-m", type=float, nargs=2, default=(0.3, 1.0), metavar=("MIN", "MAX"),
                   help="sizes of the flights' setpoint steps, m, heights 0.4-1.8 m "
                   "(default 0.3 1.0; at most 1.4)")
    p.add_argument("--held", type=float, default=0.0,
                   help="fraction of the flights that start held on the floor for 40-120 s, "
                   "then let go (the integrator at its clamp)")
    p.add_argument("--freeze-blocks", default="",
                   help="parameter blocks that keep their start values, comma-separated "
                   "net:pattern (e.g. i:enc_*,i:hid_w), or 'integrator' for the designed "
                   "integral net's counting blocks (training/evolve.py INTEGRATOR_BLOCKS)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    p.add_argument("--quiet", action="store_true")


def _blocks(text: str) -> tuple[str, ...]:
    from blimp_snn_core.training.evolve import INTEGRATOR_BLOCKS

    out: list[str] = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        out.extend(INTEGRATOR_BLOCKS if item == "integrator" else (item,))
    return tuple(out)


def run_evolve(args: argparse.Namespace) -> int:
    from blimp_snn_core.training.evolve import ClosedLoopTrainer, EvolveConfig

    cfg = EvolveConfig(
        mode=args.mode, pd_file=args.pd_file, i_file=args.i_file,
        generations=args.generations, popsize=args.popsize, blimps=args.blimps,
        flight_s=args.flight_s, hold_s=tuple(args.hold_s), test_flights=args.test_flights,
        seed=args.seed,
        stdev=args.stdev, test_every=args.test_every, checkpoint_every=args.checkpoint_every,
        pd_data=args.pd_data, i_data=args.i_data, imitation_weight=args.imitation_weight,
        behaviour_weight=args.behaviour_weight, frozen=(args.freeze,) if args.freeze else (),
        frozen_blocks=_blocks(args.freeze_blocks), takeoff=args.takeoff, held=args.held,
        pd_odd=args.pd_odd, buoyancy_g=tuple(args.buoyancy_g),
        step_m=tuple(args.step_m), extra_delay=tuple(args.extra_delay),
    )  # fmt: skip
    tr = ClosedLoopTrainer(cfg, args.out)
    _resume_or_check(tr, args.resume)
    finished = tr.run(progress=not args.quiet)
    print(f"{'finished' if finished else 'interrupted'} at generation {tr.generation}: "
          f"best test cost {tr.best_test:.4f} m (generation {tr.best_generation})")  # fmt: skip
    for name, path in tr.outputs.items():
        print(f"  {name}: {path}")
    return 0 if finished else 130


def add_design(p: argparse.ArgumentParser) -> None:
    from blimp_snn_core.training.design import D_LEVELS_M, D_SCALE, I_RIDGE, P_LEVELS_M

    p.add_argument("--out", type=Path, required=True, help="controller file to write")
    p.add_argument("--net", choices=("pd", "i"), default="pd",
                   help="pd: the PD-LIF/pair start (a P and a D path); i: the IWTA-LIF/pair "
                   "integral start (a count of e read out by a staircase)")  # fmt: skip
    p.add_argument("--d-scale", type=_finite(0.0), default=D_SCALE,
                   help="pd: derivative gain, x Kd per pulse-second")
    p.add_argument("--p-levels", type=_levels, default=P_LEVELS_M,
                   help="pd: the proportional levels, m, comma-separated (P + 2 x D levels "
                   "= 20 pairs)")  # fmt: skip
    p.add_argument("--d-levels", type=_levels, default=D_LEVELS_M,
                   help="pd: the derivative levels, m, comma-separated (default "
                   + ",".join(f"{c:g}" for c in D_LEVELS_M) + ")")  # fmt: skip
    p.add_argument("--p-top", type=_finite(0.0, strict=True), default=None,
                   help="pd: the error the last P level stands for up to, m (default: as "
                   "far above it as the midpoint below; 1.5 holds Kp x 1.5 m beyond it, "
                   "more than the integral's clamp; at most ~1.6, the decoder weight's "
                   "bound: training/design.py)")  # fmt: skip
    p.add_argument("--ridge", type=_finite(0.0), default=None,
                   help=f"i: ridge on the decoder fit (default {I_RIDGE:g}; training/design.py)")
    p.add_argument("--no-limit", action="store_true",
                   help="i: no limiter neurons (IWTA-LIF; winds up past the clamp)")
    p.add_argument("--e-sat", type=_finite(0.0, strict=True), default=None,
                   help="i: conditional integration, the net integrates Ki x clip(e, "
                   "+-E_SAT) m (a level code, R-LIF/full; training/design.py E_SAT_M); "
                   "default: a rate code, linear to 1 m (R-LIF/pair)")  # fmt: skip
    p.add_argument("--uncentred", action="store_true",
                   help="i, with --e-sat: the first level placement (runs 46-50 and the "
                   "shipped snn_full's net: counts 1-2 cm errors 1.5x); refused without it")


def _levels(text: str) -> tuple[float, ...]:
    try:
        levels = tuple(float(c) for c in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of metres: {text!r}") from exc
    if not all(math.isfinite(x) for x in levels):
        raise argparse.ArgumentTypeError(f"not finite: {text!r}")
    return levels


def _finite(low: float, *, strict: bool = False):
    """An argparse type: a finite number >= ``low`` (> with ``strict``); nan, inf and a
    negative ridge were taken, and refused only later as a broken output file."""

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(x) or x < low or (strict and x == low):
            raise argparse.ArgumentTypeError(
                f"{text}: need a finite number {'>' if strict else '>='} {low:g}")
        return x

    return parse


def _check_out_file(path: Path) -> None:
    """Refuse an output file path whose folder is missing, or that is a folder."""
    if path.is_dir():
        raise ConfigError(str(path), None, "is a folder: --out names the controller file")
    if not path.parent.is_dir():
        raise ConfigError(str(path), None, f"its folder {path.parent} does not exist: create "
                          "it or choose another --out")  # fmt: skip


def run_design(args: argparse.Namespace) -> int:
    from blimp_snn_core.training.design import designed_i, designed_pd

    _check_out_file(args.out)
    try:
        if args.net == "pd":
            cf = designed_pd(d_scale=args.d_scale, d_levels=args.d_levels, p_levels=args.p_levels,
                             p_top_m=args.p_top)  # fmt: skip
        else:
            cf = designed_i(ridge=args.ridge, limit=not args.no_limit, e_sat=args.e_sat,
                        centred=not args.uncentred)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    flag = "--pd-file" if args.net == "pd" else "--i-file"
    from blimp_snn_core.spec import HIDDEN_NAMES  # (not from training.sweep: it loads torch,
    # and a design is numpy only: it failed where torch is not installed, the onboard set)

    kind = "PD" if args.net == "pd" else "integral"
    name = f"{kind} {HIDDEN_NAMES[cf.spec.hidden]}/{cf.spec.connectivity}"
    try:
        saved = cf.save(args.out)
    except OSError as exc:
        raise ConfigError(str(args.out), None, f"cannot write: {exc.strerror or exc}") from None
    print(f"designed {name} start: {saved} "
          f"(evolve it: blimp-snn evolve {flag} {args.out} ...)")  # fmt: skip
    return 0
