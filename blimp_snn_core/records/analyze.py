"""``blimp-snn analyze``: step-response figures of recorded runs, compared per controller.

One or more MCAP files (our recorder's or ``ros2 bag record``'s) are read into
:class:`~blimp_snn_core.records.flights.Flight` series (rules in
:mod:`blimp_snn_core.records.flights`), cut at the setpoint steps and scored with
:mod:`blimp_snn_core.metrics` by :func:`analyze_flight`: the one scoring of a run, which
``blimp-snn sim`` (on the MCAP it just wrote) and ``check`` use too. Runs are grouped by
controller mode (read from the recording); each group gets
the mean and spread (sample standard deviation, min, max) of every summary figure, and the
plot draws the paper's Figs. 8-10: every run thin, the group mean thick, the setpoint dashed,
the command and the controller's terms in panels below.

``--evaluate MODE`` re-runs another controller open loop on each run's recorded error and
compares its command with the one flown and with the reference PID (paper eq. 5, volts):
the check of a newly trained SNN against yesterday's flight before flying it.

No rclpy: this runs on a workstation with mcap and mcap-ros2-support only. Module-level
imports stay light, because ``blimp-snn --help`` builds this parser.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.jsonable import jsonable

FIG_LABELS = (  # (summary key, label, scale to the printed unit)
    ("rise_time_s", "rise time, s", 1.0),
    ("overshoot_m", "overshoot, cm", 100.0),
    ("settling_time_s", "settling time, s", 1.0),
    ("ss_error_m", "steady-state |e|, cm", 100.0),
    ("oscillation_m", "oscillation, +-cm", 100.0),
    ("effort_v", "effort |u|, V", 1.0),
)
GROUPS = ("up", "down", "steps", "hold")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN.mcap", help="recorded runs")
    p.add_argument("--plot", type=Path, default=None, help="write the figure (PNG) here")
    p.add_argument("--json", type=Path, default=None, help="write every figure as JSON here")
    p.add_argument(
        "--namespace", default="", help="the run's ROS namespace, if its topics are in one"
    )
    p.add_argument("--band", type=float, default=0.05, help="settling band, m (default 0.05)")
    p.add_argument(
        "--evaluate", default=None, metavar="MODE",
        help="re-run controller MODE (pid, pd, snn_pd, pd_snn_i, snn_full; 'mode=MODE' too) "
        "open loop on each run's recorded error and compare (plot: --plot, default "
        "RUN_eval_MODE.png beside the run)",
    )  # fmt: skip
    p.add_argument("--pd-file", default=None, help="--evaluate: PD net file (default shipped)")
    p.add_argument("--i-file", default=None, help="--evaluate: integral net file")


# ---------------------------------------------------------------------------------------------
# Step analysis
# ---------------------------------------------------------------------------------------------


@dataclass
class RunAnalysis:
    """One run's figures: its :class:`Flight`, the per-step metrics and their summary."""

    flight: Any
    steps: list
    summary: dict[str, dict[str, float]]


def analyze_flight(flight: Any, *, band_m: float = 0.05) -> RunAnalysis:
    """Step metrics of one flight on its altitude source (true altitude when recorded).

    The one scoring of a run: ``analyze`` prints it, ``check`` judges it, and ``blimp-snn
    sim`` prints it for the MCAP it just wrote (after :func:`cut_flight`).
    """
    from blimp_snn_core.metrics import step_metrics, summarize

    steps = step_metrics(
        flight.t, flight.reference, flight.altitude, flight.command, flight.boundaries,
        h0=flight.h0, band_m=band_m,
    )  # fmt: skip
    return RunAnalysis(flight, steps, summarize(steps))


def cut_flight(flight: Any, duration_s: float, h0: float | None = None) -> Any:
    """The flight up to ``duration_s`` (the schedule's end; the rest is a longer last hold).

    ``h0``: the start the first segment is measured from. The check passes the scenario's
    first setpoint, so the first segment is judged as the hold it is by design: if the
    blimp sagged while the nodes' last topics matched, that is start-up, not tracking, and
    the segment's steady-state figures still catch a blimp that never got there.
    """
    n = min(flight.t.size, max(2, round(duration_s / flight.dt)))
    return dataclasses.replace(
        flight, t=flight.t[:n], reference=flight.reference[:n], altitude=flight.altitude[:n],
        command=flight.command[:n], terms={k: v[:n] for k, v in flight.terms.items()},
        boundaries=flight.boundaries[flight.boundaries < n],
        h0=flight.h0 if h0 is None else h0,
    )  # fmt: skip


def group_stats(runs: list[RunAnalysis]) -> dict[str, dict[str, dict[str, float]]]:
    """Across runs: mean, sd (ddof 1; 0 for one run), min, max and n of each summary figure."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for group in GROUPS:
        rows = [r.summary[group] for r in runs if group in r.summary]
        if not rows:
            continue
        out[group] = {}
        for key in (*(k for k, _, _ in FIG_LABELS), "overshoot_frac", "ss_bias_m"):
            vals = np.array([row[key] for row in rows if not math.isnan(row[key])])
            out[group][key] = {
                "mean": float(vals.mean()) if vals.size else math.nan,
                "sd": float(vals.std(ddof=1)) if vals.size > 1
                else (0.0 if vals.size else math.nan),
                "min": float(vals.min()) if vals.size else math.nan,
                "max": float(vals.max()) if vals.size else math.nan,
                "n": int(vals.size),
            }
    return out


def _schedule(flight: Any) -> list[float]:
    return [round(float(flight.reference[b]), 3) for b in flight.boundaries]


def format_group(mode: str, runs: list[RunAnalysis], stats: dict) -> str:
    """Mean +- sd of each figure over the runs of one controller, by step direction."""
    short = [r.flight.name for r in runs]
    unique = len(set(short)) == len(short)
    names = ", ".join(short if unique else [str(r.flight.path) for r in runs])
    lines = [f"controller {mode}: {len(runs)} runs ({names}); mean +- sd over runs"]
    groups = [g for g in ("up", "down", "steps", "hold") if g in stats]
    head = f"  {'figure':<22}" + "".join(f"{g:>17}" for g in groups)
    lines += [head, "  " + "-" * (len(head) - 2)]
    for key, label, scale in FIG_LABELS:
        cells = []
        for g in groups:
            s = stats[g][key]
            cells.append(
                f"{'-':>17}" if math.isnan(s["mean"])
                else f"{s['mean'] * scale:>9.2f} +- {s['sd'] * scale:<4.2f}"
            )  # fmt: skip
        lines.append(f"  {label:<22}" + "".join(cells))
    schedules = {tuple(_schedule(r.flight)) for r in runs}
    if len(schedules) > 1:
        lines.append(
            "  note: these runs fly different setpoint schedules; the figures are means of "
            "each run's summary, the mean trace covers the common span only"
        )
    return "\n".join(lines)


def describe(flight: Any) -> str:
    """One header line per flight (source, altitude, time base, size), damage and notes."""
    dur = float(flight.t[-1] - flight.t[0])
    head = (
        f"{flight.path}: controller {flight.controller} (from {flight.controller_source}); "
        f"altitude from {flight.altitude_source}; time: {flight.time_base}; {dur:.1f} s, "
        f"{len(flight.boundaries)} setpoint segments, {flight.messages} messages"
    )
    extra = [f"  WARNING: {flight.damage}"] if flight.damage else []
    extra += [f"  note: {n}" for n in flight.notes]
    return "\n".join([head, *extra])


def report(runs: list[RunAnalysis], groups: dict[str, list[RunAnalysis]]) -> dict[str, Any]:
    """Everything printed, as one JSON-ready dict (NaN as null)."""
    return jsonable({
        "runs": [
            {
                "path": r.flight.path, "controller": r.flight.controller,
                "controller_source": r.flight.controller_source,
                "altitude_source": r.flight.altitude_source, "time_base": r.flight.time_base,
                "dt_s": r.flight.dt, "duration_s": float(r.flight.t[-1]),
                "messages": r.flight.messages, "damage": r.flight.damage,
                "notes": r.flight.notes, "setpoints_m": _schedule(r.flight),
                "steps": [asdict(s) for s in r.steps], "summary": r.summary,
            }
            for r in runs
        ],
        "controllers": {
            mode: {"runs": [r.flight.path for r in members], "stats": group_stats(members)}
            for mode, members in groups.items()
        },
    })  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Plot (paper Figs. 8-10)
# ---------------------------------------------------------------------------------------------


def _common(
    series: list[tuple[np.ndarray, np.ndarray]], dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean of several (t, y) over their common span, on a grid of spacing dt."""
    end = min(float(t[-1]) for t, _ in series)
    grid = np.arange(0.0, end + 1e-9, dt)
    stack = np.stack([np.interp(grid, t, y) for t, y in series])
    return grid, np.nanmean(stack, axis=0)


def plot_runs(path: Path, groups: dict[str, list[RunAnalysis]]) -> Path:
    """Altitude (runs thin, mean thick, setpoint dashed), command and terms below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    has_terms = any(r.flight.terms for rs in groups.values() for r in rs)
    rows = 3 if has_terms else 2
    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.6 * rows + 1), sharex=True,
                             gridspec_kw={"height_ratios": [2] + [1] * (rows - 1)})  # fmt: skip
    a_alt, a_cmd = axes[0], axes[1]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    term_styles = ("-", "--", ":", "-.", (0, (5, 1)))
    drawn_ref = False
    for gi, (mode, runs) in enumerate(groups.items()):
        c = colors[gi % len(colors)]
        flights = [r.flight for r in runs]
        dt = flights[0].dt
        for f in flights:
            a_alt.plot(f.t, f.altitude, color=c, lw=0.6, alpha=0.45)
            if not np.all(np.isnan(f.command)):
                a_cmd.plot(f.t, f.command, color=c, lw=0.5, alpha=0.4)
        src = flights[0].altitude_source.split(" ")[0]
        g, m = _common([(f.t, f.altitude) for f in flights], dt)
        a_alt.plot(g, m, color=c, lw=2.0, label=f"{mode}: mean of {len(flights)} ({src})")
        if not drawn_ref:
            a_alt.plot(flights[0].t, flights[0].reference, "k--", lw=1.0, label="setpoint")
            drawn_ref = True
        cmds = [(f.t, f.command) for f in flights if not np.all(np.isnan(f.command))]
        if cmds:
            g, m = _common(cmds, dt)
            a_cmd.plot(g, m, color=c, lw=1.6, label=f"{mode} command (mean)")
        if has_terms:
            names = sorted({t for f in flights for t in f.terms})
            for k, term in enumerate(names):
                tc = colors[(gi + k + 1) % len(colors)] if len(groups) == 1 else c
                ls = term_styles[k % len(term_styles)] if len(groups) > 1 else "-"
                ser = [(f.t, f.terms[term]) for f in flights if term in f.terms]
                for t, y in ser:
                    axes[2].plot(t, y, color=tc, lw=0.4, alpha=0.35, ls=ls)
                g, m = _common(ser, dt)
                axes[2].plot(g, m, color=tc, lw=1.4, ls=ls, label=f"{mode}: {term}")
    a_alt.set_ylabel("altitude, m")
    a_alt.legend(loc="upper left", fontsize=8)
    n = sum(len(rs) for rs in groups.values())
    a_alt.set_title(f"step responses, {n} run{'s' * (n > 1)}: each run thin, mean thick")
    a_cmd.set_ylabel("command, V")
    if a_cmd.get_legend_handles_labels()[0]:
        a_cmd.legend(loc="upper left", fontsize=8)
    else:  # (no motor_command recorded: say so on the panel, not with matplotlib's warning)
        a_cmd.text(0.5, 0.5, "motor_command not recorded", transform=a_cmd.transAxes,
                   ha="center", va="center", color="0.4")  # fmt: skip
    if has_terms:
        vals = np.concatenate(
            [v for rs in groups.values() for r in rs for v in r.flight.terms.values()]
        )
        top = float(np.nanpercentile(np.abs(vals), 99.5)) if vals.size else 1.0
        axes[2].set_ylim(-1.2 * max(top, 0.5), 1.2 * max(top, 0.5))  # one-tick kicks off-scale
        axes[2].set_ylabel("terms, V")
        axes[2].legend(loc="upper left", fontsize=7, ncol=5)
    axes[-1].set_xlabel("time from the first setpoint, s")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# Open-loop re-evaluation
# ---------------------------------------------------------------------------------------------


@dataclass
class Evaluation:
    """A controller re-run on a flight's error, beside the command flown and the PID target."""

    flight: Any
    mode: str
    t: np.ndarray
    error: np.ndarray
    error_source: str
    command: np.ndarray
    terms: dict[str, np.ndarray]
    flown: np.ndarray
    pid_target: np.ndarray
    term_targets: dict[str, np.ndarray]
    resets: int
    figures: dict[str, dict[str, float]]
    pairing: str = ""


def _replay(ctl: Any, error: np.ndarray, resets: np.ndarray) -> tuple[np.ndarray, dict]:
    ctl.reset()
    out = np.empty(error.size)
    terms: dict[str, list[float]] = {}
    for k, e in enumerate(error.tolist()):
        if resets[k]:
            ctl.reset()
        out[k] = ctl.step(e)
        for name, v in ctl.terms.items():
            terms.setdefault(name, []).append(v)
    return out, {n: np.array(v) for n, v in terms.items() if len(v) == error.size}


def _compare(u: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    from blimp_snn_core.loss import loss, mae, pearson

    ok = np.isfinite(u) & np.isfinite(ref)
    if ok.sum() < 2:
        return {"loss": math.nan, "mae_v": math.nan, "pearson": math.nan, "n": int(ok.sum())}
    return {"loss": float(loss(u[ok], ref[ok])), "mae_v": float(mae(u[ok], ref[ok])),
            "pearson": float(pearson(u[ok], ref[ok])), "n": int(ok.sum())}  # fmt: skip


def parse_mode(text: str) -> str:
    """``snn_full`` or ``mode=snn_full`` -> ``snn_full`` (validated by build_controller)."""
    return text.split("=", 1)[1].strip() if text.startswith("mode=") else text.strip()


def evaluate(
    flight: Any, mode: str, *, pd_file: str | None = None, i_file: str | None = None
) -> Evaluation:
    """Run ``mode`` open loop on the flight's recorded error; compare (paper eq. 5, volts).

    The controller is stepped once per recorded tick and reset where the error has a gap of
    the controller node's ``reset_after_s`` or more, as the node resets after a fault that long
    (:func:`blimp_snn_core.gate.reset_flags`).
    The PID target is the reference PID (params/pid.yaml) on the same error; SNN terms are
    also compared with their training targets (``dataset.targets``: PD, I).
    """
    from blimp_snn_core.controllers import build_controller
    from blimp_snn_core.dataset import targets
    from blimp_snn_core.gate import reset_flags
    from blimp_snn_core.pid import load_pid_gains

    gains = load_pid_gains()
    ctl = build_controller(mode, gains=gains, pd_file=pd_file, i_file=i_file)
    t, e, src = flight.error_signal()
    gap = reset_flags(t)
    u, terms = _replay(ctl, e, gap)
    pid_u, _ = _replay(build_controller("pid", gains=gains), e, gap)
    flown, pairing = flight.command_at_ticks(t, src)
    term_targets = {}
    if "snn_pd" in terms:
        term_targets["snn_pd"] = targets("pd", e)
    if "snn_i" in terms:
        term_targets["snn_i"] = targets("i", e)
    figures = {
        f"{mode} vs flown": _compare(u, flown),
        f"{mode} vs PID target": _compare(u, pid_u),
        f"flown ({flight.controller}) vs PID target": _compare(flown, pid_u),
    }
    for name, tgt in term_targets.items():
        kind = "PD" if name == "snn_pd" else "I"
        figures[f"{name} term vs {kind} training target"] = _compare(terms[name], tgt)
    return Evaluation(flight, mode, t, e, src, u, terms, flown, pid_u, term_targets,
                      int(gap.sum()), figures, pairing)  # fmt: skip


def format_evaluation(ev: Evaluation) -> str:
    f = ev.flight
    lines = [
        f"{f.path}: {ev.mode} re-run open loop on the recorded error ({ev.error_source}, "
        f"{ev.t.size} ticks, {ev.resets} resets at gaps >= 1 s); flown: "
        f"{f.controller}, its command {ev.pairing}",
        f"  {'comparison':<40} {'loss (eq. 5)':>12} {'MAE V':>8} {'pearson':>8}",
    ]
    for name, v in ev.figures.items():
        if math.isnan(v["loss"]):
            lines.append(f"  {name:<40} {'-':>12} {'-':>8} {'-':>8}  (no overlapping samples)")
        else:
            lines.append(
                f"  {name:<40} {v['loss']:>12.3f} {v['mae_v']:>8.3f} {v['pearson']:>8.3f}"
            )
    return "\n".join(lines)


def plot_evaluation(path: Path, ev: Evaluation) -> Path:
    """Error on top; the re-run command, the flown one and the PID target; terms below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(10, 8), sharex=True,
                                     gridspec_kw={"height_ratios": [1, 2, 1.4]})  # fmt: skip
    a1.plot(ev.t, ev.error, lw=0.8, color="k")
    a1.set_ylabel("error, m")
    a1.set_title(f"{ev.flight.name}: {ev.mode} open loop on the recorded error")
    a2.plot(ev.t, ev.pid_target, "k--", lw=1.0, label="reference PID target")
    a2.plot(ev.t, ev.flown, lw=0.9, color="0.5", label=f"flown ({ev.flight.controller})")
    key = next(iter(ev.figures))
    a2.plot(ev.t, ev.command, lw=1.0, label=f"{ev.mode} (loss vs flown "
            f"{ev.figures[key]['loss']:.3f})")  # fmt: skip
    a2.set_ylabel("command, V")
    a2.legend(loc="upper left", fontsize=8)
    for name, v in ev.terms.items():
        a3.plot(ev.t, v, lw=0.9, label=name)
        if name in ev.term_targets:
            a3.plot(ev.t, ev.term_targets[name], lw=0.8, ls="--", label=f"{name} target")
    a3.set_ylabel("terms, V")
    a3.set_xlabel("time from the first setpoint, s")
    a3.legend(loc="upper left", fontsize=8, ncol=4)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# Command
# ---------------------------------------------------------------------------------------------


def _cannot_write(flag: str, path: Path, exc: OSError) -> ConfigError:
    """An output that cannot be written, named by its option and path (not a traceback)."""
    where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(path) else ""
    return ConfigError(f"{flag} {path}", None, f"cannot write{where}: {exc.strerror or exc}")


def write_json(path: Path, doc: Any) -> None:
    """Write the ``--json`` report, making its folder; an OSError names the path."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, indent=1) + "\n")
    except OSError as exc:
        raise _cannot_write("--json", path, exc) from None
    print(f"json: {path}")


def _write_plot(flag: str, path: Path, draw: Any, *data: Any) -> None:
    """Draw a figure with ``draw(path, *data)``; an OSError names the option and path."""
    try:
        print(f"plot: {draw(path, *data)}")
    except OSError as exc:
        raise _cannot_write(flag, path, exc) from None


def run(args: argparse.Namespace) -> int:
    from blimp_snn_core.inputs import check_plot_path
    from blimp_snn_core.metrics import format_table
    from blimp_snn_core.records.flights import load_flight

    # before reading any run: `nan > 0` is False, and a NaN band made every step "settled"
    if not (math.isfinite(args.band) and args.band > 0):
        raise ConfigError("--band", None, f"must be a finite number > 0 m, got {args.band}")
    check_plot_path("--plot", args.plot, make_folder=True)  # analyze creates its folder
    flights = [load_flight(p, namespace=args.namespace) for p in args.runs]
    if args.evaluate is not None:
        return _run_evaluate(args, flights)
    runs = [analyze_flight(f, band_m=args.band) for f in flights]
    groups: dict[str, list[RunAnalysis]] = {}
    for r in runs:
        groups.setdefault(r.flight.controller, []).append(r)
        print(describe(r.flight))
        print(format_table(r.steps, r.summary))
        print()
    if len(runs) > 1:
        for mode, members in groups.items():
            print(format_group(mode, members, group_stats(members)))
            print()
    if args.json is not None:
        write_json(args.json, report(runs, groups))
    if args.plot is not None:
        _write_plot("--plot", args.plot, plot_runs, groups)
    return 0


def _run_evaluate(args: argparse.Namespace, flights: list) -> int:
    mode = parse_mode(args.evaluate)
    evals = []
    for k, f in enumerate(flights):
        ev = evaluate(f, mode, pd_file=args.pd_file, i_file=args.i_file)
        evals.append(ev)
        if f.damage:
            print(f"{f.path}: WARNING: {f.damage}")
        print(format_evaluation(ev))
        if args.plot is not None:
            png = args.plot if len(flights) == 1 else args.plot.with_name(
                f"{args.plot.stem}_{k}{args.plot.suffix}")
        else:
            png = f.path.with_name(f"{f.path.stem}_eval_{mode}.png")
        _write_plot("--plot" if args.plot is not None else "plot", png, plot_evaluation, ev)
    if args.json is not None:
        write_json(args.json, jsonable([
            {"path": ev.flight.path, "mode": ev.mode, "error_source": ev.error_source,
             "ticks": int(ev.t.size), "resets": ev.resets, "figures": ev.figures}
            for ev in evals
        ]))  # fmt: skip
    return 0
