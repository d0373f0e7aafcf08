"""Build the results section of docs/training.md from the committed training artefacts.

    bash docs/train_behaviour.sh          # imitation on the behaviour datasets (runs/behaviour)
    bash docs/evolve_shipped.sh           # closed-loop evolution from them (runs/evolve)
    .venv/bin/python docs/make_training_report.py [--ship] [--seeds 5]

``--ship`` copies the evolved nets to params/ (the shipped defaults) and each run's log,
curve and controller files to docs/training_runs/; the report then reads only committed
files (docs/training_runs/, params/), so anyone can regenerate it. It rewrites the part of
docs/training.md between its ``results`` markers and docs/img/*.png. The sections after
the end marker (runs 55-74: held down, odd symmetry, latency) are written by hand and kept.
"""

from __future__ import annotations

import argparse
import csv
import functools
import gzip
import shutil
from pathlib import Path

import numpy as np
from probe_beyond import probe_table  # docs/, beside this script

from blimp_snn_core import behaviour as bh
from blimp_snn_core.controllers import DEFAULT_I_FILE, DEFAULT_PD_FILE, SHIPPED, build_controller
from blimp_snn_core.dataset import build
from blimp_snn_core.evaluation import run_validation
from blimp_snn_core.loss import loss
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.spec import HIDDEN_NAMES
from blimp_snn_core.training.design import E_SAT_M, WIDE_D_LEVELS_M, designed_i, designed_pd
from blimp_snn_core.training.evolve import TEST_SEED
from blimp_snn_core.training.fitness import sample_flights
from blimp_snn_core.training.probes import VERSION as PROBES_VERSION

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs"
STORE = ROOT / "docs" / "training_runs"
IMG = ROOT / "docs" / "img"
PARAMS = ROOT / "params"
DOC = ROOT / "docs" / "training.md"
START, END = "<!-- results:start -->", "<!-- results:end -->"

IMITATION = {"pd": "behaviour_pd_lif_s0", "i": "behaviour_i_iwta_s0"}
"""The shipped imitation nets (snn_pd, pd_snn_i): seed 0 of each, the lowest test loss."""
SEEDS = {"pd": [f"behaviour_pd_lif_s{s}" for s in range(3)],
         "i": [f"behaviour_i_iwta_s{s}" for s in range(3)]}  # fmt: skip
"""Every imitation seed of docs/train_behaviour.sh (those not run are left out)."""
CHOICES = {"full + clip (defaults)": SEEDS["pd"],
           "separable + resample": [f"choices_50k_separable_resample_s{s}" for s in range(3)]}
"""docs/compare_cma_budget.sh: PD-LIF covariance and bounds at 50,000 generations."""
EVOLVED = "evolve_held47_oddw_s65"
"""Run 65: the shipped snn_full PD net (run 47's evolved on; docs/training.md)."""
RUN47 = "evolve_d6c_fz_s47"
"""Run 47: the snn_full pair before it."""
RUN44 = "evolve_d6_fz_s44"
"""Run 44: the previous snn_full pair (the rate-coded integral net)."""
LEVELS = STORE / "evolve_start" / "snn_i_rlif_levels.json"
"""The level-coded integral net (``design --net i --e-sat 0.3``): the shipped pd_snn_i."""
LEVELS_FIRST = STORE / "evolve_d6c_fz_s46" / "snn_i_rlif.json"
"""Its first level placement (``--uncentred``), frozen in runs 46-50 and 55-69 (snn_full)."""
RUN15 = "evolve_des_jt_s1"
"""Run 15: the previous snn_full pair."""
RUN10 = "evolve_pdi_beh_w1_s0"
"""Run 10's integral net: the previous pd_snn_i, and the integral start of runs 12-20."""
PD_SNN_I = "evolve_pdi_v6w03_s7"
"""Run 23: the previous pd_snn_i integral net (the shipped one is the level-coded design)."""
PDI_RUNS = {
    RUN10: "10. pd_snn_i: I net beside the classic PD, identity cost v2 (the previous pd_snn_i)",
    "evolve_pdi_v5_s1": "17. pd_snn_i from run 10's I net, identity cost v5, weight 1",
    "evolve_pdi_v5w03_s2": "18. pd_snn_i from run 10's I net, identity cost v5, weight 0.3 "
                           "(a +0.38 V bias at e = 0)",
    "evolve_pdi_from16_s4": "20. pd_snn_i from run 16's I net, identity cost v5, weight 1",
    PD_SNN_I: "23. pd_snn_i from run 10's I net, identity cost v6, weight 0.3 (the previous "
              "pd_snn_i)",
    "evolve_pdc_fb_s39": "39. pd_snn_i from the designed integral net (counting blocks "
                         "frozen, readout evolved), identity cost v6, weight 1",
    "evolve_pdto_fb_s42": "42. run 39 with half of the flights taking off from the floor",
    "evolve_pdc_clip_fb_s48": "48. pd_snn_i from the level-coded integral net (conditional "
                              "integration; counting blocks frozen, readout evolved), "
                              "take-off flights",
}
"""The closed-loop evolution runs of pd_snn_i (the integral net beside the classic PD)."""
EXPERIMENTS = {
    "evolve_cl_only_s0": "1. joint PD + I from the imitation pair, closed loop only, 120 s flights",
    "evolve_joint_reg_s0": "2. joint PD + I, imitation weight 1, 180 s flights",
    "evolve_pd_w1_s0": "3. PD only (I frozen), imitation weight 1",
    "evolve_pd_w03_s0": "4. PD only (I frozen), imitation weight 0.3, step 0.05",
    "evolve_pd_w0_s0": "5. PD only (I frozen), closed-loop cost only, step 0.05",
    "evolve_full_s0": "6. joint, closed-loop cost only, 180 s flights, from run 1's pair "
                      "(the previous snn_full)",
    "evolve_beh_w1_s0": "7. joint from the imitation pair, identity cost v1, weight 1",
    "evolve_beh2_w1_s0": "8. joint from run 7's pair, identity cost v2 (slopes), weight 1",
    "evolve_beh3_w1_s0": "9. joint from run 8's pair, identity cost v2, weight 1",
    "evolve_beh3v3_w1_s0": "11. joint from run 8's pair, identity cost v3 (large errors), "
                           "weight 1",
    "evolve_pdfz_s0": "12. 50k imitation PD beside run 10's I net (frozen), PD evolved, "
                      "identity cost v3, stopped",
    "evolve_jt50_s1": "13. joint from the 50k imitation PD and run 10's I net, identity "
                      "cost v3, stopped",
    "evolve_des_fz_s0": "14. designed PD start beside run 10's I net (frozen), PD evolved, "
                        "identity cost v3",
    RUN15: "15. joint from the designed PD start and run 10's I net, identity cost v3 "
           "(the previous snn_full)",
    "evolve_des_jt2_s2": "16. joint from run 15's pair, identity cost v5, weight 1",
    "evolve_des_jt3_s3": "19. joint from run 16's pair, identity cost v5, weight 1",
    "evolve_des_w03_s5": "21. joint from run 15's pair, identity cost v5, weight 0.3",
    "evolve_des16_w03_s6": "22. joint from run 16's pair, identity cost v5, weight 0.3",
    "evolve_des_v6_s8": "24. joint from run 15's pair, identity cost v6, weight 0.3",
    "evolve_des_v6_s9": "25. joint from run 15's pair, identity cost v6, weight 0.3",
    "evolve_fz16_s10": "26. run 16's PD net beside its I net (frozen), PD evolved, identity "
                       "cost v6",
    "evolve_fz16d_s11": "27. designed PD start beside run 16's I net (frozen), PD evolved, "
                        "identity cost v6",
    "evolve_d115_s12": "28. run 16's pair, I decoder x1.15 by hand, identity cost v6, weight 1",
    "evolve_d115_s13": "29. run 16's pair, I decoder x1.15 by hand, identity cost v6, "
                       "weight 0.3",
    "evolve_dsc_fz_s37": "37. designed PD start (wide D levels) beside the designed integral "
                         "net (frozen), PD evolved, identity cost v6",
    "evolve_dsc_fb_s38": "38. the same, with the integral net's readout evolved too (its "
                         "counting blocks frozen)",
    "evolve_dto_fz_s40": "40. run 37 with half of the flights taking off from the floor",
    "evolve_dto_fb_s41": "41. run 38 with half of the flights taking off from the floor",
    "evolve_d6_fz_s43": "43. designed PD start with 6 derivative levels (to 0.95 m) beside "
                        "the designed integral net (frozen), PD evolved, take-off flights",
    RUN44: "44. run 43, seed 44 (the snn_full before run 47)",
    "evolve_d6_fz_s45": "45. run 43, seed 45",
    "evolve_d6c_fz_s46": "46. runs 43-45 with the level-coded integral net (conditional "
                         "integration) in place of the rate-coded one",
    RUN47: "47. run 46, seed 47 (the previous snn_full)",
    "evolve_c44_fz_s49": "49. run 44's PD net beside the level-coded integral net (frozen), "
                         "500 generations",
    "evolve_c44_fz_s50": "50. run 49, seed 50",
    "evolve_d6l_fz_s51": "51. run 47's recipe beside the centred level code",
    "evolve_d6l_fz_s52": "52. run 51, seed 52",
    "evolve_d6l16_fz_s53": "53. run 51 with 16 flights a generation (8 before), seed 53",
    "evolve_d6l16_fz_s54": "54. run 53, seed 54",
    "evolve_held47_s55": "55. run 47's pair on, a quarter of the flights held down 40-120 s",
    "evolve_held47_s56": "56. run 55, seed 56",
    "evolve_d6t_held_s57": "57. the --p-top 1.5 design, run 47's recipe + held flights",
    "evolve_d6t_held_s58": "58. run 57, seed 58",
    "evolve_d6t_held_s59": "59. run 57, seed 59",
    "evolve_d58_b16_s60": "60. run 58's PD net on, 16 flights a generation",
    "evolve_d6t_odd_s61": "61. run 58's recipe + the odd-symmetry hinge (--pd-odd 1)",
    "evolve_d6t_odd_s62": "62. run 61, seed 62",
    "evolve_d6t_oddw_s63": "63. run 61 + blimps down to -15 g",
    "evolve_d6t_oddw_s64": "64. run 63, seed 64",
    EVOLVED: "65. run 47's PD net on: held flights, the odd hinge, blimps down to -15 g "
             "(shipped snn_full)",
    "evolve_held47_oddw_s66": "66. run 65, seed 66",
    "evolve_held47_oddw_s67": "67. run 65, seed 67",
    "evolve_held47_oddws_s68": "68. run 65 + steps of up to 1.4 m",
    "evolve_held47_oddws_s69": "69. run 68, seed 69",
    "evolve_d65_delay_s70": "70. run 65's PD net on, 0-3 extra samples of lidar delay",
    "evolve_d65_delay_s71": "71. run 70, seed 71",
    "evolve_held47_oddwd_s72": "72. run 65's recipe with the delays of run 70",
    "evolve_d71_tk_s73": "73. run 71's PD net on, three quarters take-off, blimps to -20 g",
    "evolve_d71_tk_s74": "74. run 73, seed 74",
}
"""The closed-loop evolution runs of snn_full, in the order they were made."""
PAPER_TABLE_II = {"pd": 0.68}  # paper: PD LIF test loss (unit unstated)


def ship() -> None:
    """Copy run artefacts into docs/training_runs and the evolved nets into params/."""
    pairs = {run: RUNS / "behaviour" / run.removeprefix("behaviour_")
             for runs in SEEDS.values() for run in runs}  # fmt: skip
    pairs |= {run: RUNS / "choices_50k" / run.removeprefix("choices_50k_")
              for run in CHOICES["separable + resample"]}  # fmt: skip
    pairs |= {run: RUNS / "evolve" / run.removeprefix("evolve_")
              for run in [*EXPERIMENTS, *PDI_RUNS]}  # fmt: skip
    pairs = {k: v for k, v in pairs.items() if (v / "log.csv").exists()}
    pairs["evolve_start"] = RUNS / "evolve" / "start"  # the imitation nets runs 7 and 10 began from
    designed_pd().save(STORE / "evolve_start" / "snn_pd_lif_designed.json")  # runs 14, 15
    designed_pd(d_levels=WIDE_D_LEVELS_M).save(STORE / "evolve_start" / "snn_pd_lif_wide.json")
    designed_i().save(STORE / "evolve_start" / "snn_i_rlif_designed.json")  # runs 34-36
    designed_i(e_sat=E_SAT_M).save(LEVELS)  # the shipped pd_snn_i; runs 51, 52
    for name, src in pairs.items():
        dst = STORE / name
        dst.mkdir(parents=True, exist_ok=True)
        for f in [*src.glob("*.json"), src / "log.csv", src / "curve.png"]:
            if f.exists():
                shutil.copy2(f, dst / f.name)
        log = dst / "log.csv"
        if log.exists() and log.stat().st_size > 1_000_000:  # 50k-generation logs: ~5 MB
            with log.open("rb") as a, gzip.GzipFile(dst / "log.csv.gz", "wb", mtime=0) as b:
                shutil.copyfileobj(a, b)
            log.unlink()
    for kind, name in SHIPPED["snn_full"].items():
        shutil.copy2(net_file(EVOLVED, kind), PARAMS / name)
    shutil.copy2(STORE / IMITATION["pd"] / "snn_pd_lif.json", PARAMS / DEFAULT_PD_FILE)
    shutil.copy2(STORE / IMITATION["i"] / "snn_i_iwta.json", PARAMS / DEFAULT_I_FILE)
    designed_i(e_sat=E_SAT_M).save(PARAMS / SHIPPED["pd_snn_i"]["i"])  # PD_SNN_I: designed


def net_file(run: str, kind: str) -> Path:
    """The ``kind`` net a stored run wrote (``snn_i_iwta.json``, ``snn_i_rlif.json``...)."""
    found = sorted((STORE / run).glob(f"snn_{kind}_*.json"))
    if len(found) != 1:
        raise FileNotFoundError(f"{STORE / run}: need one snn_{kind}_*.json, found {found}")
    return found[0]


def nets() -> dict[str, dict[str, Path]]:
    """The three generations of each net: paper data, behaviour data, evolved (shipped)."""
    return {
        "pd": {"imitation, paper data (params/paper)": PARAMS / "paper" / "snn_pd_lif.json",
               "imitation, behaviour data (shipped, snn_pd)": PARAMS / DEFAULT_PD_FILE,
               "designed start (training/design.py)":
                   STORE / "evolve_start" / "snn_pd_lif_designed.json",
               "snn_full pair, evolved in closed loop": PARAMS / SHIPPED["snn_full"]["pd"]},
        "i": {"imitation, paper data (params/paper)": PARAMS / "paper" / "snn_i_iwta.json",
              "imitation, behaviour data (shipped imitation net)": PARAMS / DEFAULT_I_FILE,
              "pd_snn_i run 23, evolved beside the classic PD (the previous pd_snn_i)":
                  STORE / PD_SNN_I / "snn_i_iwta.json",
              "pd_snn_i, level-coded design (conditional integration, shipped)":
                  PARAMS / SHIPPED["pd_snn_i"]["i"],
              "snn_full, the first level placement, frozen beside the PD nets of runs 47 and 65":
                  PARAMS / SHIPPED["snn_full"]["i"]},
    }  # fmt: skip


def open_loop_loss(cf: ControllerFile, seqs) -> float:
    vals = []
    for s in seqs:
        net = cf.build()
        out = np.array([net.step(e) for e in s.error.tolist()])
        vals.append(float(loss(out[None], s.target)[0]))
    return float(np.mean(vals))


def log_summary(run: str) -> tuple[int, float, float]:
    """Generations, wall seconds and best test figure of a committed run log."""
    path = STORE / run / "log.csv"
    with (path.open() if path.exists() else gzip.open(f"{path}.gz", "rt")) as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    return int(last["generation"]), float(last["elapsed_s"]), float(last["best_test"])


def budget_table() -> str:
    lines = ["| stage | net(s) | data / cost | generations | wall time | best test figure |",
             "|---|---|---|---:|---:|---:|"]  # fmt: skip
    for kind, runs in SEEDS.items():
        name = "PD LIF" if kind == "pd" else "integral IWTA-LIF"
        for run in (r for r in runs if (STORE / r).exists()):
            g, s, b = log_summary(run)
            lines.append(f"| imitation | {name}, seed {run[-1]} | behaviour dataset, loss eq. 5 "
                         f"(V) | {g:,} | {s / 60:.0f} min | {b:.3f} |")  # fmt: skip
    for run in (r for r in CHOICES["separable + resample"] if (STORE / r).exists()):
        g, s, b = log_summary(run)
        lines.append(f"| imitation, separable + resample | PD LIF, seed {run[-1]} | behaviour "
                     f"dataset (V) | {g:,} | {s / 60:.0f} min | {b:.3f} |")  # fmt: skip
    for run, label in [*EXPERIMENTS.items(), *PDI_RUNS.items()]:
        if not (STORE / run).exists():
            continue
        g, s, b = log_summary(run)
        lines.append(f"| closed-loop evolution | {label} | 8 randomised flights per "
                     f"generation, cost in m | {g:,} | {s / 60:.0f} min | {b:.3f} |")  # fmt: skip
    return "\n".join(lines)


def seeds_table() -> str:
    """Every imitation seed: best test loss, and its required behaviour checks."""
    lines = ["| net | seed | generations | best test loss, V | behaviour checks |",
             "|---|---:|---:|---:|---|"]  # fmt: skip
    for kind, runs in SEEDS.items():
        name = "PD LIF" if kind == "pd" else "I IWTA-LIF"
        for run in (r for r in runs if (STORE / r).exists()):
            g, _, b = log_summary(run)
            hidden = "lif" if kind == "pd" else "iwta"
            r = bh.inspect_file(STORE / run / f"snn_{kind}_{hidden}.json")
            req = [c for c in r.checks if c.required]
            failed = ", ".join(c.name for c in req if not c.passed) or "-"
            ok = f"{sum(c.passed for c in req)}/{len(req)}"
            lines.append(f"| {name} | {run[-1]} | {g:,} | {b:.3f} | {ok} (failed: {failed}) |")
    return "\n".join(lines)


def choices_table() -> str:
    """Covariance and bound handling at the paper's budget (PD LIF, 3 seeds each)."""
    lines = ["| PD LIF, 50,000 generations | seeds | best test loss per seed, V | mean |",
             "|---|---:|---|---:|"]  # fmt: skip
    for label, runs in CHOICES.items():
        done = [r for r in runs if (STORE / r).exists() and log_summary(r)[0] >= 50_000]
        vals = [log_summary(r)[2] for r in done]
        if vals:
            lines.append(f"| {label} | {len(vals)} | {', '.join(f'{v:.3f}' for v in vals)} | "
                         f"{np.mean(vals):.3f} |")  # fmt: skip
    return "\n".join(lines)


def loss_table() -> str:
    data = {r: {k: build(k, 100, 0, recipe=r).test for k in ("pd", "i")}
            for r in ("paper", "behaviour")}  # fmt: skip
    lines = [
        "| net | version | test loss, paper data | test loss, behaviour data | paper |",
        "|---|---|---:|---:|---:|",
    ]
    for kind, versions in nets().items():
        for label, path in versions.items():
            cf = ControllerFile.load(path)
            a = open_loop_loss(cf, data["paper"][kind])
            b = open_loop_loss(cf, data["behaviour"][kind])
            ref = PAPER_TABLE_II.get(kind) if "paper data" in label else None
            name = type_name(cf)
            lines.append(f"| {name} | {label} | {a:.3f} | {b:.3f} | "
                         f"{'' if ref is None else f'{ref:.2f}'} |")  # fmt: skip
    return "\n".join(lines)


def type_name(cf: ControllerFile) -> str:
    """``PD LIF``, ``I IWTA-LIF``, ``I R-LIF``: the net's kind and hidden type."""
    return f"{'PD' if cf.net == 'pd' else 'I'} {HIDDEN_NAMES[cf.spec.hidden]}"


def behaviour_table() -> tuple[str, dict[str, bh.BehaviourReport]]:
    reports: dict[str, bh.BehaviourReport] = {}
    pd_e = (-1.0, -0.2, -0.05, 0.05, 0.2, 1.0)
    lines = ["| net | version | checks | " + " | ".join(f"e = {e:+g} m" for e in pd_e)
             + " | apparent Kd, 0.05 / 0.1 / 0.2 m/s |",
             "|---|---|---|" + "---:|" * len(pd_e) + "---|"]  # fmt: skip
    ilines = [
        "| net | version | checks | +0.2 m at 30 s (of Ki e t) | -0.2 m at 30 s | "
        "rises 10-30 s (+0.2 m) | keeps level after pulse |",
        "|---|---|---|---:|---:|---|---:|",
    ]
    for kind, versions in nets().items():
        for label, path in versions.items():
            r = bh.inspect_file(path)
            reports[f"{kind}: {label}"] = r
            req = [c for c in r.checks if c.required]
            ok = f"{sum(c.passed for c in req)}/{len(req)}"
            if kind == "pd":
                tgt = {e: bh.target_of("pd", np.array([e]))[0] for e in pd_e}
                cells = [f"{r.held_output(e, 30.0):+.2f} ({tgt[e]:+.2f})" for e in pd_e]
                kd = " / ".join("{:+.1f}, {:+.1f}".format(*[p.kd_v_s_m for p in r.derivative
                                                            if p.speed_m_s == v])
                                for v in bh.TRIANGLE_SPEEDS)  # fmt: skip
                cells.append(kd)
                lines.append(f"| PD LIF | {label} | {ok} | " + " | ".join(cells) + " |")
            else:
                ki_t = 0.2 * 0.2475 * 30.0
                up, dn = r.held_output(0.2, 30.0), r.held_output(-0.2, 30.0)
                rise = r.check("i_rising_e=+0.2")
                keep = r.pulse.output_v[-1] / r.pulse.level_v if r.pulse.level_v else float("nan")
                ilines.append(f"| {type_name(ControllerFile.load(path))} | {label} | {ok} | "
                              f"{100 * up / ki_t:.0f} % | "
                              f"{100 * dn / -ki_t:.0f} % | {'yes' if rise.passed else 'no'} | "
                              f"{100 * keep:.0f} % |")  # fmt: skip
    pd_note = ("Cells: held-error output at 30 s, V (target Kp e in brackets); apparent Kd "
               "on the error triangles of `blimp-snn inspect`, V s/m, for +e and -e at each "
               "speed (target 4.62). ")
    return (pd_note + "\n\n" + "\n".join(lines) + "\n\n" + "\n".join(ilines)), reports


def experiments_table() -> str:
    """Each evolution run's pair: closed-loop cost, imitation losses, behaviour checks."""
    from blimp_snn_core.pid import REFERENCE_GAINS
    from blimp_snn_core.population.flight import fly
    from blimp_snn_core.training.fitness import cost_terms

    ts = sample_flights((0, TEST_SEED), 16, 180.0, hold_range_s=(15.0, 50.0))
    data = {k: build(k, 100, 0).test for k in ("pd", "i")}
    from blimp_snn_core.training.probes import identity_cost

    lines = [
        "| run | generations | closed-loop cost, m | steady-state term, m | contact term | "
        "L_PD, V | L_I, V | identity cost PD / I, V | PD checks | I checks |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    res = fly("pid", ts, gains=REFERENCE_GAINS, record=False)
    t = cost_terms(res, ts)
    lines.append(f"| reference PID | - | {t['cost'].mean():.3f} | {t['steady'].mean():.3f} | "
                 f"{t['contact'].mean():.3f} | - | - | - | - | - |")  # fmt: skip
    start = STORE / "evolve_start"
    pairs = [("imitation pair, 8,673 / 5,371 generations (the start of runs 1-11)",
              start / "snn_pd_lif.json", start / "snn_i_iwta.json", "-"),
             ("imitation pair, 50,000 generations (the shipped imitation nets)",
              STORE / IMITATION["pd"] / "snn_pd_lif.json",
              STORE / IMITATION["i"] / "snn_i_iwta.json", "-")]  # fmt: skip
    for run, label in EXPERIMENTS.items():
        if not (STORE / run).exists():
            continue
        g = log_summary(run)[0]
        pairs.append((label, net_file(run, "pd"), net_file(run, "i"), g))
    pairs.append(("designed PD beside run 10's I net (the start of runs 14 and 15)",
                  start / "snn_pd_lif_designed.json", STORE / RUN10 / "snn_i_iwta.json", "-"))
    pairs.append(("designed PD (wide D levels) beside the designed integral net (the start of "
                  "runs 34 and 35)", start / "snn_pd_lif_wide.json",
                  start / "snn_i_rlif_designed.json", "-"))
    pairs.append(("designed integral net beside the classic PD (the start of run 36)",
                  None, start / "snn_i_rlif_designed.json", "-"))
    pairs.append(("level-coded integral net (conditional integration) beside the classic PD "
                  "(the shipped pd_snn_i)", None, LEVELS, "-"))
    pairs.append(("the same, its first level placement, beside the classic PD (the start "
                  "of run 48)", None, LEVELS_FIRST, "-"))
    pairs.append(("imitation I (5,371 generations) beside the classic PD: run 10's start",
                  None, start / "snn_i_iwta.json", "-"))  # fmt: skip
    for run, label in PDI_RUNS.items():
        if (STORE / run).exists():
            pairs.append((label, None, net_file(run, "i"), log_summary(run)[0]))
    for label, pdf, idf, g in pairs:
        i = ControllerFile.load(idf)
        pd = ControllerFile.load(pdf) if pdf else None
        res = fly("snn_full" if pd else "pd_snn_i", ts, i=(i.spec, i.values[None]),
                  pd=(pd.spec, pd.values[None]) if pd else None, record=False)  # fmt: skip
        t = cost_terms(res, ts)
        checks = []
        for path in (pdf, idf):
            if path is None:
                checks.append("-")
                continue
            r = bh.inspect_file(path)
            req = [c for c in r.checks if c.required]
            checks.append(f"{sum(c.passed for c in req)}/{len(req)}")
        lpd = f"{open_loop_loss(pd, data['pd']):.3f}" if pd else "-"
        li = open_loop_loss(i, data["i"])
        ipd = f"{identity_cost('pd', pd.spec, pd.values[None])[0]:.3f}" if pd else "-"
        ii = identity_cost("i", i.spec, i.values[None])[0]
        lines.append(f"| {label} | {g if g == '-' else f'{g:,}'} | {t['cost'].mean():.3f} | "
                     f"{t['steady'].mean():.3f} | {t['contact'].mean():.3f} | {lpd} | "
                     f"{li:.3f} | {ipd} / {ii:.3f} | {checks[0]} | {checks[1]} |")  # fmt: skip
    return "\n".join(lines)


DESIGNED_RUNS = [
    ("run 37 snn_full", "snn_full", {"pd_file": STORE / "evolve_dsc_fz_s37" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_dsc_fz_s37" / "snn_i_rlif.json"}),
    ("run 38 snn_full", "snn_full", {"pd_file": STORE / "evolve_dsc_fb_s38" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_dsc_fb_s38" / "snn_i_rlif.json"}),
    ("run 39 pd_snn_i", "pd_snn_i", {"i_file": STORE / "evolve_pdc_fb_s39" / "snn_i_rlif.json"}),
    ("run 40 snn_full", "snn_full", {"pd_file": STORE / "evolve_dto_fz_s40" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_dto_fz_s40" / "snn_i_rlif.json"}),
    ("run 41 snn_full", "snn_full", {"pd_file": STORE / "evolve_dto_fb_s41" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_dto_fb_s41" / "snn_i_rlif.json"}),
    ("run 42 pd_snn_i", "pd_snn_i", {"i_file": STORE / "evolve_pdto_fb_s42" / "snn_i_rlif.json"}),
    ("run 43 snn_full", "snn_full", {"pd_file": STORE / "evolve_d6_fz_s43" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_d6_fz_s43" / "snn_i_rlif.json"}),
    ("run 44 snn_full", "snn_full", {"pd_file": STORE / RUN44 / "snn_pd_lif.json",
                                     "i_file": STORE / RUN44 / "snn_i_rlif.json"}),
    ("run 45 snn_full", "snn_full", {"pd_file": STORE / "evolve_d6_fz_s45" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_d6_fz_s45" / "snn_i_rlif.json"}),
    ("run 46 snn_full", "snn_full", {"pd_file": STORE / "evolve_d6c_fz_s46" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_d6c_fz_s46" / "snn_i_rlif.json"}),
    ("run 44 PD + first level code", "snn_full", {
        "pd_file": STORE / RUN44 / "snn_pd_lif.json", "i_file": LEVELS_FIRST}),
    ("run 47 PD + centred level code", "snn_full", {
        "pd_file": STORE / RUN47 / "snn_pd_lif.json", "i_file": LEVELS}),
    ("run 49 snn_full", "snn_full", {"pd_file": STORE / "evolve_c44_fz_s49" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_c44_fz_s49" / "snn_i_rlif.json"}),
    ("run 50 snn_full", "snn_full", {"pd_file": STORE / "evolve_c44_fz_s50" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_c44_fz_s50" / "snn_i_rlif.json"}),
    ("run 51 snn_full", "snn_full", {"pd_file": STORE / "evolve_d6l_fz_s51" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_d6l_fz_s51" / "snn_i_rlif.json"}),
    ("run 52 snn_full", "snn_full", {"pd_file": STORE / "evolve_d6l_fz_s52" / "snn_pd_lif.json",
                                     "i_file": STORE / "evolve_d6l_fz_s52" / "snn_i_rlif.json"}),
    ("run 53 snn_full", "snn_full", {
        "pd_file": STORE / "evolve_d6l16_fz_s53" / "snn_pd_lif.json",
        "i_file": STORE / "evolve_d6l16_fz_s53" / "snn_i_rlif.json"}),
    ("run 54 snn_full", "snn_full", {
        "pd_file": STORE / "evolve_d6l16_fz_s54" / "snn_pd_lif.json",
        "i_file": STORE / "evolve_d6l16_fz_s54" / "snn_i_rlif.json"}),
    ("pd_snn_i, first level code", "pd_snn_i", {"i_file": LEVELS_FIRST}),
    ("run 23 pd_snn_i", "pd_snn_i", {"i_file": STORE / PD_SNN_I / "snn_i_iwta.json"}),
    ("run 48 pd_snn_i", "pd_snn_i", {
        "i_file": STORE / "evolve_pdc_clip_fb_s48" / "snn_i_rlif.json"}),
]  # fmt: skip
"""Evolved pairs with a designed integral net (and run 23, the previous pd_snn_i),
validated beside the shipped ones."""

PROBED = {
    "snn_full (run 65)": (STORE / EVOLVED / "snn_pd_lif.json", STORE / EVOLVED / "snn_i_rlif.json"),
    "run 47": (STORE / RUN47 / "snn_pd_lif.json", STORE / RUN47 / "snn_i_rlif.json"),
    "run 44": (STORE / RUN44 / "snn_pd_lif.json", STORE / RUN44 / "snn_i_rlif.json"),
    "run 44 PD + first level code": (STORE / RUN44 / "snn_pd_lif.json", LEVELS_FIRST),
    "run 51": (STORE / "evolve_d6l_fz_s51" / "snn_pd_lif.json",
               STORE / "evolve_d6l_fz_s51" / "snn_i_rlif.json"),
    "run 52": (STORE / "evolve_d6l_fz_s52" / "snn_pd_lif.json",
               STORE / "evolve_d6l_fz_s52" / "snn_i_rlif.json"),
    "pd_snn_i (level-coded I)": ("", LEVELS),
    "pd_snn_i run 23": ("", STORE / PD_SNN_I / "snn_i_iwta.json"),
}  # fmt: skip
"""The shipped controllers and the candidates beside them on docs/probe_beyond.py."""


def designed_table(v) -> str:
    """Cases passed and each controller's figures on the cases any of them fails."""
    names = [n for n in v.controllers if n != "pid"]
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    verdicts = {n: v.verdict(n) for n in names}
    lines.append("| cases passed | " + " | ".join(
        f"{verdicts[n]['passed']} of {verdicts[n]['cases']}" for n in names) + " |")
    bad = [c.name for c in v.cases if any(c.name in verdicts[n]["failed"] for n in names)]
    for case in ["default", *[b for b in bad if b != "default"]]:
        cells = []
        for n in names:
            s = v.summary[(n, case)]
            fail = verdicts[n]["failed"].get(case)
            cells.append(f"{100 * s['ss_error_m']:.1f} cm, {100 * s['max_overshoot_m']:.0f} cm"
                         f", contact {s['contact_runs']}/{len(v.seeds)}"
                         + (f" (FAIL {', '.join(fail)})" if fail else ""))
        p = v.summary[("pid", case)]
        lines.append(f"| {case} (PID {100 * p['ss_error_m']:.1f} cm, "
                     f"{100 * p['max_overshoot_m']:.0f} cm) | " + " | ".join(cells) + " |")
    return ("Cells: steady state, largest overshoot, runs with contact.\n\n"
            + "\n".join(lines))  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ship", action="store_true")
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args(argv)
    if a.ship:
        ship()
    IMG.mkdir(exist_ok=True)
    bt, _ = behaviour_table()
    mk = {m: functools.partial(build_controller, m) for m in ("pd_snn_i", "snn_full")}
    v = run_validation(mk, seeds=tuple(range(a.seeds)), processes=2)
    fig = v.plot(IMG / "validation_fig9_fig10.png")
    verdict = {m: v.verdict(m) for m in mk}
    d = v.summary[("snn_full", "default")]
    p = v.summary[("pid", "default")]
    pi = v.summary[("pd_snn_i", "default")]

    def cm(x: float) -> str:
        return f"{100 * x:.1f}"

    designed = {label: functools.partial(build_controller, mode, **files)
                for label, mode, files in DESIGNED_RUNS}  # fmt: skip
    dv = run_validation(designed, seeds=tuple(range(a.seeds)), processes=2)

    paper = "\n".join([
        "| figure | paper, real blimp | PID here | pd_snn_i here | snn_full here |",
        "|---|---:|---:|---:|---:|",
        f"| steady-state error, cm | ±3 (full SNN), ±2 (IWTA integrator) | {cm(p['ss_error_m'])} | "
        f"{cm(pi['ss_error_m'])} | {cm(d['ss_error_m'])} |",
        f"| PID overshoot up / down, cm | 14 / 20 | {cm(p['overshoot_up_m'])} / "
        f"{cm(p['overshoot_down_m'])} | {cm(pi['overshoot_up_m'])} / "
        f"{cm(pi['overshoot_down_m'])} | "
        f"{cm(d['overshoot_up_m'])} / {cm(d['overshoot_down_m'])} |",
    ])  # fmt: skip
    body = f"""{START}
<!-- generated by docs/make_training_report.py; edit that, not this -->
## What was run (this machine, 2 cores, shared)

{budget_table()}

Imitation ran at the paper's budget, 50,000 generations of 50 individuals, for every
seed listed (`bash docs/train_behaviour.sh`, resumable; a seed not listed was not run).
These runs, several at a time on the 2 cores, ran with `NUMBA_NUM_THREADS=1` each
(measured 4x more generations/s than numba's spinning OpenMP threads then); the default
now (a crew of sleeping threads, docs/benchmarks.md) does not collapse side by side, and
one thread each stays the safe choice with more jobs than cores. Logs and curves:
docs/training_runs/.

### Seeds

{seeds_table()}

The shipped imitation nets are seed 0 of each: for the PD net the seed with the lowest
test loss and the only one that keeps the sign of every held error; for the integral net
the seed every evolution run started from (runs 1-11 began from its 5,371-generation
state), kept so the shipped files share one lineage even where another seed's test loss
is lower.

### Covariance and bounds at the paper's budget

{choices_table()}

## Open loop: how the datasets change Table II

Test loss (paper eq. 5, volts) of each version of the nets on both test sets. The
behaviour test set holds a randomised-blimp flight and a held-error sequence.

{loss_table()}

## Behaviour checks (`blimp-snn inspect`)

{bt}

## Closed loop: the evolution's own held-out flights

The evolution runs of this session, each pair on the same 16 held-out randomised
flights (180 s, holds 15-50 s; cost terms of `training/fitness.py`, mean per flight),
with its imitation test losses on the behaviour datasets, its identity cost under the
current definition (`training/probes.py` v{PROBES_VERSION}; each run was made under the
version its label gives) and the required behaviour checks passed (`blimp-snn inspect`):

{experiments_table()}

## Closed-loop validation (`blimp-snn validate`, {a.seeds} seeds, shipped nets)

Verdicts: pd_snn_i passes {verdict["pd_snn_i"]["passed"]} of {verdict["pd_snn_i"]["cases"]}
cases, snn_full {verdict["snn_full"]["passed"]} of {verdict["snn_full"]["cases"]}.

```
{v.table()}
```

![Figs. 9 and 10](img/{fig.name})

### The other runs with a designed integral net (37-54; runs 55-69 below the results)

Same validation, same seeds, for the evolved pairs whose integral net is one of the
designs (`training/design.py`; every open-loop check passes), and run 23, the previous
pd_snn_i:

{designed_table(dv)}

### Beyond the validation (`docs/probe_beyond.py`)

1.4 m steps on variations beyond the training range and beyond validate's unseen cases.
No training run saw them; they were run after runs 44-50 existed and were used to choose
among the pairs that passed validation (docs/training.md below), so for that choice they
are not unseen either.

{probe_table({k: (str(a_), str(b_)) for k, (a_, b_) in PROBED.items()})}

## Beside the paper's real-blimp figures

{paper}

Ours are simulated (true altitude, default negatively buoyant blimp, mean of {a.seeds}
seeds, 1 m steps both ways); the paper's are one real blimp.
{END}"""
    text = DOC.read_text()
    i, j = text.index(START), text.index(END) + len(END)
    DOC.write_text(text[:i] + body + text[j:])
    print(f"wrote {DOC} and {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
