"""``blimp-snn sim``: the whole closed loop over ROS 2, one process per node.

Process model: every node runs as its own console script (``sim``, ``setpoint``,
``controller``, ``motor`` with the ``sim`` backend, ``recorder``), exactly as on the blimp,
talking over real DDS. Why processes rather than one executor: rclpy runs callbacks under
one GIL, so one process would put the simulator's 100 Hz physics and the controller's tick
on the same core and in each other's way; separate processes use both cores of the build
machine (and the Pi's four), keep each node's timing its own, exercise the deployed
console scripts and DDS transport, and run the recorder (someone else's node) untouched.
The cost is start-up (the ROS wheels' bootstrap re-exec: ~1-2 s per process, in parallel).

Isolation: the children and this process join a private ``ROS_DOMAIN_ID`` (chosen from the
process id unless ``--domain-id``) with discovery limited to localhost, so a simulated
``motor_command`` can never reach a real blimp on the network.

Sequence: start the simulator paused (its clock reads 0), start the other nodes with
``use_sim_time``, wait until every node's publishers and subscriptions are matched, unpause
the simulator through its ``paused`` parameter, and record the loop in this process (a
small monitor node) until the schedule's end in simulated time. Then SIGINT every child
(the recorder finalises its MCAP), compute the step metrics on the true altitude
(:mod:`blimp_snn_core.metrics`), print the table and write a PNG. Ctrl-C (SIGINT reaches
the children too) or SIGTERM ends early the same way: the MCAP is finalised and the metrics
cover what was flown; the exit code is then 130.
"""

from __future__ import annotations

import bisect
import importlib.util
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from blimp_snn_core.controllers import MODES, build_controller
from blimp_snn_core.errors import BlimpSnnError, ConfigError, ControllerFileError
from blimp_snn_core.resources import param_file

DT_S = 0.1
NODES = ("sim", "setpoint", "controller", "motor", "recorder")
RECORDED = [
    "/range", "/altitude_setpoint", "/motor_command", "/controller/error", "/actuator_state",
    "/sim/altitude", "/diagnostics", "/controller/p", "/controller/i",
    "/controller/d", "/controller/snn_pd", "/controller/snn_i",
]  # fmt: skip
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0


class Interrupted(Exception):
    """SIGINT or SIGTERM while the loop runs."""


@dataclass
class Series:
    """(time, value) samples of one signal, in simulated seconds."""

    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)

    def add(self, t: float, v: float) -> None:
        self.t.append(t)
        self.v.append(v)

    def at(self, grid: np.ndarray, default: float = np.nan) -> np.ndarray:
        """The latest sample at or before each grid time (zero-order hold)."""
        out = np.full(grid.size, default)
        for k, tk in enumerate(grid.tolist()):
            i = bisect.bisect_right(self.t, tk + 1e-9) - 1
            if i >= 0:
                out[k] = self.v[i]
        return out


def resolve_mode(mode: str, pd_file: str, i_file: str) -> tuple[str, str]:
    """The mode to fly, and a notice when an SNN mode falls back to PID (no shipped nets)."""
    if mode not in MODES:
        raise ConfigError("--mode", None, f"{mode!r} is not one of {', '.join(MODES)}")
    try:
        build_controller(mode, pd_file=pd_file or None, i_file=i_file or None)
    except ControllerFileError as exc:
        if "is shipped yet" not in str(exc):
            raise
        return "pid", (
            f"NOTICE: mode {mode} needs a trained controller, and none is shipped yet ({exc}). "
            "Flying the reference PID instead; pass --pd-file / --i-file to fly an SNN."
        )
    return mode, ""


def child_env(domain_id: int) -> dict[str, str]:
    """The full environment (the ROS wheels need LD_LIBRARY_PATH) plus isolation."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def exe(name: str) -> str:
    """A console script of this installation (beside the running interpreter)."""
    path = Path(sys.executable).parent / name
    if not path.exists():
        raise ConfigError(name, None, f"console script not found at {path}; run `make sim`")
    return str(path)


def node_commands(
    *, mode: str, pd_file: str, i_file: str, levels: list[float], hold_s: float, speed: float,
    buoyancy: str, seed: int, h0: float, mcap: Path | None,
) -> dict[str, list[str]]:  # fmt: skip
    """The command line of each node: its params file, then this run's overrides."""

    def cmd(name: str, *params: str, sim_time: bool = True) -> list[str]:
        out = [exe(name), "--ros-args"]
        if (param_file(".") / f"{name}.yaml").exists():
            out += ["--params-file", str(param_file(f"{name}.yaml"))]
        if sim_time:
            out += ["-p", "use_sim_time:=true"]
        for p in params:
            out += ["-p", p]
        return out

    cmds = {
        "sim": cmd(
            "sim", f"real_time_factor:={speed}", "paused:=true", f"buoyancy:={buoyancy}",
            f"seed:={seed}", f"initial_altitude_m:={h0}", sim_time=False,
        ),
        "setpoint": cmd(
            "setpoint", "schedule:=steps",
            "levels:=[" + ",".join(f"{x:.6f}" for x in levels) + "]", f"hold_s:={hold_s}",
        ),
        "controller": cmd(
            "controller", f"mode:={mode}",
            *([f"pd_file:={pd_file}"] if pd_file else []),
            *([f"i_file:={i_file}"] if i_file else []),
        ),
        "motor": cmd("motor", "backend:=sim"),
    }  # fmt: skip
    if mcap is not None:
        cmds["recorder"] = cmd(
            "recorder", f"path:={mcap}", "topics:=[" + ",".join(RECORDED) + "]"
        )
    return cmds


def run_loop(
    *,
    mode: str = "snn_full",
    pd_file: str = "",
    i_file: str = "",
    levels: list[float] | None = None,
    hold_s: float = 70.0,
    speed: float = 5.0,
    buoyancy: str = "negative",
    seed: int = 0,
    out_dir: str | Path = "runs",
    domain_id: int | None = None,
    record: bool = True,
    plot: bool = True,
) -> int:
    """Fly the schedule over ROS 2; print the metrics; return the exit code."""
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float64

    from blimp_snn_core.metrics import format_table, step_metrics
    from blimp_snn_ros.common import (
        COMMAND_QOS,
        COMMAND_TOPIC,
        ERROR_TOPIC,
        RANGE_TOPIC,
        SENSOR_QOS,
        SETPOINT_QOS,
        SETPOINT_TOPIC,
        SIM_ALTITUDE_TOPIC,
        TERM_TOPIC,
    )

    levels = list(levels) if levels else [0.5, 1.0, 1.5, 1.0, 0.5]
    if hold_s < DT_S or not 0.01 <= speed <= 100:
        raise ConfigError("--hold/--speed", None, "need hold >= 0.1 s and 0.01 <= speed <= 100")
    asked = mode
    mode, notice = resolve_mode(mode, pd_file, i_file)
    if notice:
        print(notice, flush=True)
    terms = list(build_controller(mode, pd_file=pd_file or None, i_file=i_file or None).terms)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if record and importlib.util.find_spec("blimp_snn_ros.recorder") is None:
        print("warning: the recorder node is not installed; no MCAP this run", flush=True)
        record = False
    mcap = (out / f"sim_{mode}.mcap").resolve() if record else None
    if mcap is not None and mcap.exists():
        mcap.unlink()
    domain = domain_id if domain_id is not None else 150 + os.getpid() % 80
    duration = hold_s * len(levels)
    h0 = levels[0]
    cmds = node_commands(
        mode=mode, pd_file=pd_file, i_file=i_file, levels=levels, hold_s=hold_s, speed=speed,
        buoyancy=buoyancy, seed=seed, h0=h0, mcap=mcap,
    )  # fmt: skip
    print(
        f"{mode} on the {buoyancy} blimp over ROS 2 (domain {domain}), setpoints "
        f"{', '.join(f'{x:g}' for x in levels)} m held {hold_s:g} s, {speed:g}x real time"
        + (f" (asked for {asked})" if asked != mode else ""),
        flush=True,
    )

    env = child_env(domain)
    children: dict[str, subprocess.Popen] = {}
    logs = {name: open(out / f"{name}.log", "w") for name in cmds}
    interrupted = False

    stopped: list[int] = []

    def on_term(signum, frame):
        # Only record: raising here could fire inside the conversion of a message being
        # taken (rclpy then raises RuntimeError instead). The loops below check the flag.
        stopped.append(signum)

    def check() -> None:
        if stopped:
            raise Interrupted

    old_term = signal.signal(signal.SIGTERM, on_term)
    # Ctrl-C must end the run cleanly even when SIGINT was ignored at start-up (a
    # background job of a non-interactive shell inherits SIG_IGN, and Python then
    # never raises KeyboardInterrupt).
    old_int = signal.signal(signal.SIGINT, on_term)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(
        "sim_monitor", context=ctx, parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    sig: dict[str, Series] = {k: Series() for k in ("alt", "range", "ref", "u", "e", *terms)}

    def now() -> float:
        return node.get_clock().now().nanoseconds * 1e-9

    def rec(key: str):
        return lambda msg: sig[key].add(now(), float(msg.data))

    node.create_subscription(
        PointStamped, SIM_ALTITUDE_TOPIC,
        lambda m: sig["alt"].add(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.point.z),
        COMMAND_QOS,
    )  # fmt: skip
    node.create_subscription(
        Range, RANGE_TOPIC,
        lambda m: sig["range"].add(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.range),
        SENSOR_QOS,
    )  # fmt: skip
    node.create_subscription(Float64, SETPOINT_TOPIC, rec("ref"), SETPOINT_QOS)
    node.create_subscription(Float64, COMMAND_TOPIC, rec("u"), COMMAND_QOS)
    node.create_subscription(Float64, ERROR_TOPIC, rec("e"), COMMAND_QOS)
    for term in terms:
        node.create_subscription(Float64, TERM_TOPIC.format(term), rec(term), COMMAND_QOS)

    wall0 = time.monotonic()
    try:
        for name, argv in cmds.items():
            children[name] = subprocess.Popen(
                argv, env=env, stdout=logs[name], stderr=subprocess.STDOUT
            )
        _wait_ready(node, ex, children, record=mcap is not None, check=check)
        client = AsyncParameterClient(node, "sim")
        fut = client.set_parameters([Parameter("paused", value=False)])
        unpause_deadline = time.monotonic() + 10.0
        while not fut.done() and time.monotonic() < unpause_deadline:
            ex.spin_once(timeout_sec=0.05)
            check()
        if not fut.done():
            raise ConfigError("sim", "paused", "the simulator did not answer the unpause")
        print(f"all nodes up after {time.monotonic() - wall0:.1f} s; flying", flush=True)
        t_fly = time.monotonic()
        next_report = duration / 5
        deadline = t_fly + 3 * duration / speed + 60
        while now() < duration:
            ex.spin_once(timeout_sec=0.05)
            check()
            dead = [n for n, p in children.items() if p.poll() is not None]
            if dead:
                raise ConfigError(dead[0], None, f"node exited early; see {out / dead[0]}.log")
            if time.monotonic() > deadline:
                raise ConfigError("sim", None, "simulated time stopped advancing")
            if now() >= next_report:
                print(f"  t = {now():5.0f} s of {duration:g} s", flush=True)
                next_report += duration / 5
        wall_fly = time.monotonic() - t_fly
    except (KeyboardInterrupt, Interrupted):
        interrupted = True
        wall_fly = time.monotonic() - wall0
        print(f"\ninterrupted at t = {now():.1f} s; stopping the nodes", flush=True)
    finally:
        t_sim = now()
        _stop(children)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for f in logs.values():
            f.close()
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)

    for name, p in children.items():
        if p.returncode not in (0, -signal.SIGINT):
            print(f"warning: {name} exited with {p.returncode}; see {out / name}.log")
    n = int(min(t_sim, duration) / DT_S + 1e-6)
    if n < 2 or not sig["alt"].t:
        print("too little flown to score")
        return 130 if interrupted else 1
    grid = np.arange(n) * DT_S
    ref = sig["ref"].at(grid, default=levels[0])
    alt = sig["alt"].at(grid, default=h0)
    cmd = sig["u"].at(grid, default=0.0)
    bounds = np.concatenate([[0], np.flatnonzero(np.abs(np.diff(ref)) > 1e-9) + 1])
    steps = step_metrics(grid, ref, alt, cmd, bounds, h0=h0)
    print(
        f"flew {t_sim:.1f} s simulated in {wall_fly:.1f} s wall "
        f"({t_sim / max(wall_fly, 1e-9):.1f}x); figures from the true altitude (sim/altitude)"
    )
    print(format_table(steps))
    if mcap is not None:
        print(f"MCAP: {mcap}" if mcap.exists() else f"warning: no MCAP written at {mcap}")
    if plot:
        png = (out / f"sim_{mode}.png").resolve()
        _plot(png, grid, ref, alt, sig["range"], cmd, {t: sig[t].at(grid) for t in terms}, mode)
        print(f"plot: {png}")
    return 130 if interrupted else 0


def _wait_ready(node, ex, children, *, record: bool, check=lambda: None) -> None:
    """Until every node is up and its topics are matched (or a child died, or ``check``
    raises: the caller's stop flag)."""
    need_pubs = {"motor_command": 1, "actuator_state": 1, "altitude_setpoint": 1, "range": 1}
    need_subs = {"range": 2 + record, "motor_command": 2 + record, "actuator_state": 1 + record,
                 "altitude_setpoint": 2 + record}  # fmt: skip
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        ex.spin_once(timeout_sec=0.1)
        check()
        dead = [n for n, p in children.items() if p.poll() is not None]
        if dead:
            raise ConfigError(dead[0], None, f"node exited during start-up (code "
                              f"{children[dead[0]].returncode}); see its .log")  # fmt: skip
        names = set(node.get_node_names())
        ok = names >= set(children) and all(
            node.count_publishers(t) >= k for t, k in need_pubs.items()
        ) and all(node.count_subscribers(t) >= k for t, k in need_subs.items())
        if ok:
            return
        if time.monotonic() > deadline:
            missing = sorted(set(children) - names)
            raise ConfigError("start-up", None, f"nodes not ready after {START_TIMEOUT_S:g} s"
                              f" (missing: {missing or 'topic matches'})")  # fmt: skip


def _stop(children: dict[str, subprocess.Popen]) -> None:
    """SIGINT every child (clean shutdown: zero thrust, finalised MCAP); kill stragglers."""
    for p in children.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for p in children.values():
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _plot(png, grid, ref, alt, rng: Series, cmd, terms: dict[str, np.ndarray], mode) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    a1.plot(rng.t, rng.v, lw=0.5, color="0.6", label="range (lidar)")
    a1.plot(grid, alt, lw=1.2, label="altitude (true)")
    a1.plot(grid, ref, "k--", lw=1, label="setpoint")
    a1.set_ylabel("m")
    a1.legend(loc="upper left", fontsize=8)
    a1.set_title(f"blimp-snn sim over ROS 2: {mode}")
    a2.plot(grid, cmd, lw=1, color="k", label="command")
    for name, v in terms.items():
        a2.plot(grid, v, lw=0.7, label=name)
    a2.set_ylabel("V")
    a2.set_xlabel("simulated time, s")
    a2.legend(loc="upper left", fontsize=8, ncol=4)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run without the blimp-snn CLI (``python -m blimp_snn_ros.loop``)."""
    from blimp_snn_core.cli import main as cli_main

    return cli_main(["sim", *(argv if argv is not None else sys.argv[1:])])


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BlimpSnnError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
