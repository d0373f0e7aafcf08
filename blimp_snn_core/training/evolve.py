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
* *Flights of 180 s with holds of 15-50 s*: long enough for the steady state that the
  validation judges (the last 10 s of 70 s holds) to be part of the cost; with 15-25 s
  holds the tail window sits inside the integrator's transient.
* *Common random numbers*: each generation draws one set of K flights (its seed logged in
  the ``dataset`` column) that every individual flies, so rankings compare controllers,
  not luck; a fresh draw every generation keeps the search from fitting one set.
* *The nets stay a PD and an integrator*: closed-loop cost alone does not care which net
  does what, and a first run without any such term (1,400 generations) flew better than
  its start but turned the integral net into a negative proportional term (``blimp-snn
  inspect`` failed every integral check). Two counterweights exist:

  - ``behaviour_weight`` (m/V) x the nets' identity cost
    (:mod:`blimp_snn_core.training.probes`): held errors and pulses with a known answer,
    charged only where the PD loses the sign of e, stops growing with it or loses its
    derivative action (apparent Kd outside 0.4-2 Kd on error triangles), or the
    integrator leaves a +-40 % band around Ki * integral(e), its 5 s rises leave the
    band around the target's or its moving mean falls back, or either net pushes at
    e = 0. The gain stays free inside the band, so the loop may tune
    the nets without changing what they are. A net that passes costs 0. At 1 m/V the
    run-6 integral net (a negative P, 1.7 V) would cost 1.7 m, six times the pair's whole
    flight cost, while the imitation start costs 0.16 m.
  - ``imitation_weight`` (m/V) x (L_PD + L_I) (paper eq. 5, volts) on one sequence of each
    imitation dataset (``pd_data``, ``i_data``). It holds the nets to the PID's exact
    output, which measured stronger than needed: every run with it flew worse than
    closed-loop-only runs (docs/training.md, runs 2-4). Kept for comparison.

  The test cost uses the same terms (the datasets' test sequences), so selection sees
  the objective that training does.
* *Frozen nets* (``frozen``): a net may fly without evolving, e.g. the integral net when
  imitation already made it a good integrator (measured: the imitation IWTA-LIF net with
  the classic PD holds the default blimp to 4.4 cm) and only the PD net needs the loop:
  the search space shrinks from ~2,400 genes to 361, small enough for a full covariance.
* *Frozen blocks* (``frozen_blocks``): parts of a net keep their start values while the
  rest evolves, e.g. :data:`INTEGRATOR_BLOCKS` for the designed integral net, whose
  integration rests on exact pairings that a CMA-ES step would break.
* *Selection*: as in imitation, the mean and the generation's best are tested every
  ``test_every`` generations on a fixed, held-out set of ``test_flights`` flights, and the
  controller kept is the one with the lowest test cost.

Reproducibility and resume are those of :class:`~blimp_snn_core.training.trainer.Session`.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.dataset import Dataset
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.loss import loss
from blimp_snn_core.metrics import TAKEOFF_CLEARANCE_M
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.population import simulate
from blimp_snn_core.spec import NetSpec
from blimp_snn_core.training.fitness import (
    HELD_G,
    HELD_RANGE_S,
    STEP_RANGE_M,
    BlimpRanges,
    FitnessWeights,
    evaluate,
    sample_flights,
)
from blimp_snn_core.training.probes import PD_ODD_VERSION, identity_cost
from blimp_snn_core.training.probes import VERSION as PROBES_VERSION
from blimp_snn_core.training.trainer import Session, check_config, use_separable

EVOLVED_NETS = {"snn_full": ("pd", "i"), "pd_snn_i": ("i",), "snn_pd": ("pd",)}
"""The nets each mode evolves, in genome order."""
TEST_SEED = 1_000_003
"""Second seed word of the held-out test flights (never a generation's draw)."""


INTEGRATOR_BLOCKS: tuple[str, ...] = ("i:enc_*", "i:hid_w", "i:hid_w_rec", "i:hid_tau_syn",
                                     "i:hid_tau_th", "i:hid_w_th")  # fmt: skip
"""The blocks that make the designed integral net (training/design.py) an integrator:
its rate encoders, their exact (+w, -w) pairing into the hidden currents, tau_syn = 1
and the limiters' recurrent weights (the clamp); W^th where the net has it.
Why freeze them: the count N+ - N- cancels at e = 0 only while the pair is exact, so a
CMA-ES step of 0.02 of the range (0.08 on a hidden weight of 0.07) turns the integrator
into a drift at rest (measured: a joint run from the designed pair started at a cost of
0.75 against 0.25 with the integral net frozen). With them frozen its thresholds, leaks
and decoder weights still evolve: how the count is read out, not whether it is kept."""


def free_mask(spec: NetSpec, kind: str, frozen_blocks: Sequence[str]) -> np.ndarray:
    """Boolean mask over a ``kind`` net's flat parameters: True where the value evolves.

    A pattern that matches no block of the net is refused (a typo would otherwise freeze
    nothing, silently), except the members of :data:`INTEGRATOR_BLOCKS` when all of them
    are given (the ``integrator`` alias): each hidden type has only some of them.
    """
    free = np.ones(spec.size, dtype=bool)
    alias = set(INTEGRATOR_BLOCKS) <= set(frozen_blocks)
    for item in frozen_blocks:
        net, _, pattern = item.partition(":")
        if net != kind:
            continue
        hit = [b for b in spec.blocks if fnmatch.fnmatchcase(b.name, pattern)]
        if not hit and not (alias and item in INTEGRATOR_BLOCKS):
            names = ", ".join(b.name for b in spec.blocks)
            raise ConfigError("evolution config", "frozen_blocks", f"{item!r} matches no block "
                              f"of the {kind!r} net ({spec.hidden}/{spec.connectivity}); its "
                              f"blocks: {names}")  # fmt: skip
        for b in hit:
            free[b.start : b.stop] = False
    return free


ADDED_LATER = ("frozen_blocks", "takeoff", "held", "pd_odd", "buoyancy_g", "extra_delay",
               "step_m")
""":class:`EvolveConfig` fields added after runs existed: a run's identity leaves each out at
its default, so a run made before it resumes as it was."""


@dataclass(frozen=True)
class EvolveConfig:
    """Everything that determines an evolution run (``generations`` may grow on resume)."""

    mode: str = "snn_full"
    pd_file: str = ""
    i_file: str = ""
    generations: int = 500
    popsize: int = 50
    blimps: int = 8
    flight_s: float = 180.0
    hold_s: tuple[float, float] = (15.0, 50.0)
    test_flights: int = 16
    takeoff: float = 0.0
    """Fraction of each generation's and of the test flights that start on the floor and
    take off (``sample_flights``). Why: validation and a real flight start on the floor,
    and with 0 no run ever flew a take-off; run 38's readout learnt one that drops a
    blimp back onto the floor for 3 s (5 of 5 seeds on 15 of 20 cases)."""
    held: float = 0.0
    """Fraction of each generation's and of the test flights that start held on the floor
    for 40-120 s (``sample_flights``: ``HELD_RANGE_S``, ``HELD_G``) and are then let go.
    Why: held that long the integral net sits at its clamp (+3.3 V), and only a PD net
    that pushes down harder than that on a large negative error stops the climb; the
    pair shipped before run 65 (run 47) holds at most -2.4 V below -1 m and climbs to the
    ceiling from 45 s held on, while no evolution flight had ever been held
    (docs/training.md)."""
    buoyancy_g: tuple[float, float] = BlimpRanges.buoyancy_g
    """Range of the randomised blimps' net buoyancy, gf (``BlimpRanges.buoyancy_g``).
    Why it can be widened: validate's -10 g case sits at the default range's edge, where a
    heavy blimp's take-off is drawn least often in training (docs/training.md)."""
    extra_delay: tuple[int, int] = BlimpRanges.extra_delay
    """Range (inclusive) of the randomised blimps' extra lidar delay, samples
    (``BlimpRanges.extra_delay``). Why it can be widened: with 3-4 ticks of loop latency in
    all, every evolved PD net so far holds a limit cycle (docs/training.md)."""
    step_m: tuple[float, float] = STEP_RANGE_M
    """Sizes of the flights' setpoint steps, m (``sample_schedule``, heights 0.4-1.8 m).
    Why it can be widened: a 1.4 m step (0.4 <-> 1.8 m) is beyond the default 1 m, and a PD
    net that brakes hard enough for a held-down release can reach the floor there
    (docs/training.md)."""
    seed: int = 0
    stdev: float = 0.02
    test_every: int = 25
    checkpoint_every: int = 50
    covariance: str = "auto"
    bounds: str = "clip"
    penalty: float = 1.0
    pd_data: str = ""
    i_data: str = ""
    imitation_weight: float = 0.0
    """m of cost per V of imitation loss (paper eq. 5) on the datasets (0: off)."""
    behaviour_weight: float = 1.0
    """m of cost per V of :func:`~blimp_snn_core.training.probes.identity_cost` (0: off).
    The defaults are those of the evolution runs behind the shipped nets (docs/training.md)."""
    pd_odd: float = 0.0
    """Weight, inside the identity cost, of the PD held map's odd-symmetry hinge
    (:func:`~blimp_snn_core.training.probes.pd_odd_cost`; 0: off, as every run before it).
    Acts only with ``behaviour_weight`` > 0, on an evolved PD net."""
    frozen: tuple[str, ...] = ()
    """Nets that fly but do not evolve (e.g. ``("i",)``: the integral net stays as trained)."""
    frozen_blocks: tuple[str, ...] = ()
    """Parameter blocks that keep their start values, as ``"net:pattern"`` (fnmatch on the
    block names of :mod:`blimp_snn_core.spec`, e.g. ``"i:enc_*"``); the rest of that net
    evolves. See :data:`INTEGRATOR_BLOCKS`."""

    def __post_init__(self) -> None:
        src = "evolution config"
        checks = {
            "mode": self.mode in EVOLVED_NETS,
            "covariance": self.covariance in ("auto", "full", "separable"),
            "bounds": self.bounds in ("clip", "resample"),
            "generations": self.generations >= 1,
            "popsize": self.popsize >= 4,
            "seed": self.seed >= 0,  # (numpy's SeedSequence: a traceback for a negative one)
            "blimps": self.blimps >= 1,
            "flight_s": math.isfinite(self.flight_s) and self.flight_s >= 10.0,
            "hold_s": len(self.hold_s) == 2 and all(map(math.isfinite, self.hold_s))
            and 0 < self.hold_s[0] <= self.hold_s[1],
            "test_flights": self.test_flights >= 1,
            "takeoff": 0.0 <= self.takeoff <= 1.0,
            "extra_delay": len(self.extra_delay) == 2
            and all(isinstance(k, int) and not isinstance(k, bool) for k in self.extra_delay)
            and 0 <= self.extra_delay[0] <= self.extra_delay[1] <= 5,
            "step_m": len(self.step_m) == 2 and all(map(math.isfinite, self.step_m))
            and 0 < self.step_m[0] <= self.step_m[1] <= 1.4,
            "buoyancy_g": len(self.buoyancy_g) == 2 and all(map(math.isfinite, self.buoyancy_g))
            and -100.0 <= self.buoyancy_g[0] <= self.buoyancy_g[1] <= 100.0,
            "held": 0.0 <= self.held <= 1.0 and (
                self.held == 0 or self.flight_s > HELD_RANGE_S[1] + 20.0),
            "stdev": 0 < self.stdev <= 0.5,
            "test_every": self.test_every >= 1,
            "checkpoint_every": self.checkpoint_every >= 1,
            "penalty": math.isfinite(self.penalty) and self.penalty >= 0,
            "imitation_weight": math.isfinite(self.imitation_weight)
            and self.imitation_weight >= 0,
            "behaviour_weight": math.isfinite(self.behaviour_weight)
            and self.behaviour_weight >= 0,
            "pd_odd": math.isfinite(self.pd_odd) and self.pd_odd >= 0 and (
                self.pd_odd == 0 or self.behaviour_weight > 0),
        }
        check_config(self, src, checks)
        bad = [k for k in self.frozen if k not in EVOLVED_NETS[self.mode]]
        if bad or set(self.frozen) >= set(EVOLVED_NETS[self.mode]):
            nets = ", ".join(EVOLVED_NETS[self.mode])
            raise ConfigError(src, "frozen", f"{list(self.frozen)}: freeze some of the nets "
                              f"of {self.mode} ({nets}), not all")  # fmt: skip
        for item in self.frozen_blocks:
            kind, _, pattern = item.partition(":")
            if kind not in EVOLVED_NETS[self.mode] or kind in self.frozen or not pattern:
                raise ConfigError(src, "frozen_blocks", f"{item!r}: need net:pattern with a "
                                  f"net {self.mode} evolves ({', '.join(EVOLVED_NETS[self.mode])})")
        if self.pd_odd > 0 and ("pd" not in EVOLVED_NETS[self.mode] or "pd" in self.frozen):
            raise ConfigError(src, "pd_odd", f"{self.pd_odd}: the odd hinge acts on an evolved "
                              f"PD net, and mode {self.mode} evolves none here (or pd_odd 0)")
        for kind in EVOLVED_NETS[self.mode]:
            if kind not in self.frozen and self.imitation_weight > 0 and \
                    not getattr(self, f"{kind}_data"):
                raise ConfigError(src, f"{kind}_data", f"imitation_weight > 0 needs the {kind!r} "
                                  "dataset folder (or imitation_weight 0)")  # fmt: skip
            if not getattr(self, f"{kind}_file"):
                raise ConfigError(src, f"{kind}_file", f"mode {self.mode} evolves the {kind!r} "
                                  "net: give its imitation-trained file as the start")  # fmt: skip

    def separable(self, dim: int) -> bool:
        return use_separable(self.covariance, dim)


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
        self.flying = EVOLVED_NETS[cfg.mode]
        self.kinds = tuple(k for k in self.flying if k not in cfg.frozen)
        self.free = {k: free_mask(self.start[k].spec, k, cfg.frozen_blocks) for k in self.kinds}
        for kind, m in self.free.items():
            if not m.any():
                raise ConfigError("evolution config", "frozen_blocks", f"every block of the "
                                  f"{kind!r} net is frozen: use frozen=({kind!r},)")  # fmt: skip
        self.slices: dict[str, slice] = {}
        at = 0
        for kind in self.kinds:
            n = int(self.free[kind].sum())
            self.slices[kind] = slice(at, at + n)
            at += n
        starts = [self.start[k].spec.to_genes(self.start[k].values)[self.free[k]]
                  for k in self.kinds]  # fmt: skip
        center = np.clip(np.concatenate(starts), 0.0, 1.0)
        self._ranges = BlimpRanges(buoyancy_g=tuple(cfg.buoyancy_g),
                                   extra_delay=tuple(cfg.extra_delay))
        self.test_set = sample_flights((cfg.seed, TEST_SEED), cfg.test_flights, cfg.flight_s,
                                       hold_range_s=cfg.hold_s, takeoff=cfg.takeoff,
                                       held=cfg.held, ranges=self._ranges,
                                       step_range_m=tuple(cfg.step_m))  # fmt: skip
        self._flights = self.test_set
        self.data: dict[str, Dataset] = {}
        if cfg.imitation_weight > 0:
            for kind in self.kinds:
                ds = Dataset.load(getattr(cfg, f"{kind}_data"))
                if ds.kind != kind:
                    raise ConfigError(getattr(cfg, f"{kind}_data"), "kind",
                                      f"is a {ds.kind!r} dataset, need {kind!r}")  # fmt: skip
                self.data[kind] = ds
        self._seqs = {k: ds.train[0] for k, ds in self.data.items()}
        super().__init__(cfg, out, at, center, cfg.stdev)

    def identity(self) -> dict[str, Any]:
        """Config (less generations) and a digest of the start nets: what resume checks."""
        d = dataclasses.asdict(self.cfg)
        d.pop("generations")
        h = hashlib.sha256()
        for k in self.flying:
            h.update(np.ascontiguousarray(self.start[k].values).tobytes())
        d["start_sha256"] = h.hexdigest()
        defaults = {f.name: f.default for f in dataclasses.fields(EvolveConfig)}
        for k in ADDED_LATER:  # at their defaults, runs from before them resume as they were
            v = d[k]
            if (tuple(v) if isinstance(v, list | tuple) else v) == defaults[k]:
                d.pop(k)
        if self.cfg.pd_odd:  # its slack constants are not part of VERSION: a change is refused
            d["pd_odd_version"] = PD_ODD_VERSION
        d["weights"] = dataclasses.asdict(self.weights)
        if self.cfg.behaviour_weight > 0:
            d["identity_cost_version"] = PROBES_VERSION
        return json.loads(json.dumps(d))  # as the checkpoint stores it (tuples -> lists)

    # -- hooks ------------------------------------------------------------------------
    def next_case(self) -> int:
        case = int(self.pick.integers(2**31))
        self._flights = sample_flights((self.cfg.seed, case), self.cfg.blimps, self.cfg.flight_s,
                                       hold_range_s=self.cfg.hold_s,
                                       takeoff=self.cfg.takeoff, held=self.cfg.held,
                                       ranges=self._ranges,
                                       step_range_m=tuple(self.cfg.step_m))  # fmt: skip
        for k, ds in self.data.items():  # one imitation sequence per net, from the same case
            self._seqs[k] = ds.train[case % len(ds.train)]
        return case

    def nets(self, genes: np.ndarray) -> dict[str, tuple[Any, np.ndarray]]:
        """(spec, values (P, size)) per evolved net for rows of genes."""
        g = np.atleast_2d(genes)
        out = {}
        for k in self.kinds:
            cf, free = self.start[k], self.free[k]
            lo, hi = cf.spec.low[free], cf.spec.high[free]
            values = np.repeat(cf.values[None], g.shape[0], axis=0)
            # spec.from_genes on the free genes (the same operations, so the same bits);
            # frozen values are copied, not round-tripped through genes
            values[:, free] = lo + g[:, self.slices[k]] * (hi - lo)
            out[k] = (cf.spec, values)
        for k in self.cfg.frozen:
            cf = self.start[k]
            out[k] = (cf.spec, np.repeat(cf.values[None], g.shape[0], axis=0))
        return out

    def _cost(self, genes: np.ndarray, flights, seqs: dict[str, list]) -> np.ndarray:
        nets = self.nets(genes)
        cost = evaluate(self.cfg.mode, flights, pd=nets.get("pd"), i=nets.get("i"),
                        weights=self.weights)  # fmt: skip
        for kind, group in seqs.items():
            spec, values = nets[kind]
            for s in group:
                out = simulate(spec, values, s.error[None, :]).output[:, 0, :]
                cost = cost + self.cfg.imitation_weight * loss(out, s.target) / len(group)
        if self.cfg.behaviour_weight > 0:
            for kind in self.kinds:
                cost = cost + self.cfg.behaviour_weight * identity_cost(
                    kind, *nets[kind], odd=self.cfg.pd_odd)
        return cost

    def case_loss(self, genes: np.ndarray) -> np.ndarray:
        return self._cost(genes, self._flights, {k: [s] for k, s in self._seqs.items()})

    def test_loss(self, genes: np.ndarray) -> np.ndarray:
        return self._cost(genes, self.test_set, {k: ds.test for k, ds in self.data.items()})

    def imitation_losses(self, genes: np.ndarray) -> dict[str, float]:
        """Each evolved net's imitation test loss (V), for the provenance."""
        nets = self.nets(genes)
        out = {}
        for kind, ds in self.data.items():
            spec, values = nets[kind]
            out[kind] = float(np.mean([loss(simulate(spec, values, s.error[None, :])
                                            .output[:, 0, :], s.target)[0] for s in ds.test]))
        return out

    def controllers(self, genes: np.ndarray) -> dict[str, ControllerFile]:
        out = {}
        imitation = self.imitation_losses(genes)
        for kind in self.cfg.frozen:  # flown beside, unchanged: the file as it was trained
            cf = self.start[kind]
            out[f"snn_{kind}_{cf.spec.hidden}.json"] = cf
        for kind, (spec, values) in self.nets(genes).items():
            if kind in self.cfg.frozen:
                continue
            cf0 = self.start[kind]
            prov = {
                "method": "closed-loop evolution (blimp_snn_core.training.evolve), "
                          "warm-started from the start net (see start)",
                "mode": self.cfg.mode,
                "frozen": {k: getattr(self.cfg, f"{k}_file") for k in self.cfg.frozen},
                "frozen_blocks": [b for b in self.cfg.frozen_blocks if b.startswith(kind + ":")],
                "start": {"file": getattr(self.cfg, f"{kind}_file"),
                          "provenance": cf0.provenance},
                "generations": self.generation,
                "best_generation": self.best_generation,
                "seed": self.cfg.seed,
                "test_cost_m": self.best_test if np.isfinite(self.best_test) else None,
                "test_loss": imitation.get(kind),  # None: no dataset
                "imitation_weight": self.cfg.imitation_weight,
                "behaviour_weight": self.cfg.behaviour_weight,
                "identity_cost_v": float(identity_cost(kind, spec, values[:1],
                                                       odd=self.cfg.pd_odd)[0]),
                "pd_odd": self.cfg.pd_odd,
                "datasets": {k: getattr(self.cfg, f"{k}_data") for k in self.data},
                "fitness": {"definition": "blimp_snn_core.training.fitness.fitness",
                            "weights": dataclasses.asdict(self.weights),
                            "flights_per_generation": self.cfg.blimps,
                            "flight_s": self.cfg.flight_s,
                            "test_flights": self.cfg.test_flights,
                            "takeoff": self.cfg.takeoff,
                            "takeoff_clearance_m": TAKEOFF_CLEARANCE_M,
                            "held": self.cfg.held, "held_range_s": list(HELD_RANGE_S),
                            "held_g": HELD_G,
                            "ranges": dataclasses.asdict(self._ranges),
                            "step_m": list(self.cfg.step_m)},
                "optimizer": {"algorithm": "CMA-ES (evotorch)", "popsize": self.cfg.popsize,
                              "covariance": "separable" if self.separable else "full",
                              "bounds": self.cfg.bounds, "stdev_init": self.cfg.stdev},
            }  # fmt: skip
            name = f"snn_{kind}_{spec.hidden}.json"
            out[name] = ControllerFile(kind, spec, values[0], cf0.dt, prov)
        return out
