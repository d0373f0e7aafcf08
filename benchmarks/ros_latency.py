"""Reaction latency and CPU of the nodes under each rclpy executor, in one run.

    .venv/bin/python benchmarks/ros_latency.py [--ticks 300] [--mode pid|snn_full]
        [--executors events,single] [--rounds 2] [--sim-seconds 8]

Every node under test runs in a child process (as deployed), with ``BLIMP_SNN_EXECUTOR``
set to the executor measured; this process (always SingleThreadedExecutor) drives it:

* ``controller``: on simulated time; per tick a fresh range, then the /clock that makes the
  tick due; the wall interval from publishing the clock to receiving ``motor_command`` is
  the node's whole reaction (DDS both ways, the executor waking on the clock, the control
  law, publishing);
* ``pass-through``: the same round trip through a node that answers each /clock with a
  Float64 and computes nothing (``--baseline`` mode of this script): the floor of DDS and
  the executor, so the difference is the controller's own cost;
* ``motor``: ``motor_command`` in, ``actuator_state`` out (on sim time with no clock
  running, so its 50 Hz output timer stays quiet and every state answers a command);
* ``sim``: no reaction to time; its CPU per simulated second at 10x real time (100 physics
  steps and /clock messages, 50 ranges, 100 altitudes per simulated second).

CPU per tick is the child's user+system time (from /proc) over the measured ticks; it
includes the node's diagnostics and discovery traffic. Rounds alternate the executors so
that both see the same machine load; the table gives the median over rounds of each
round's p50, p99 and CPU, and the events / single ratio of the medians.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WARMUP = 20


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def passthrough() -> None:
    """A node that answers every /clock it sees with one Float64 on motor_command."""
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from blimp_snn_ros.common import COMMAND_QOS, COMMAND_TOPIC, run

    class Echo(Node):
        def __init__(self, **kwargs) -> None:
            super().__init__("echo", **kwargs)
            pub = self.create_publisher(Float64, COMMAND_TOPIC, COMMAND_QOS)
            self.create_subscription(Clock, "/clock", lambda m: pub.publish(Float64()), 10)

    sys.exit(run(Echo))


class Bench:
    """A probe node on its own context that drives one child node."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.child = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)  # fmt: skip
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("bench", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def spin_until(self, pred: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.001)
            if pred():
                return True
        return False

    def close(self) -> None:
        import rclpy

        self.child.terminate()
        self.child.wait(timeout=10)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def reaction(bench: Bench, ticks: int, trigger: Callable[[int], float],
             got: list[float]) -> tuple[list[float], float]:  # fmt: skip
    """Per tick: ``trigger(k)`` (returns when it sent), then the wall time to the response."""
    lat: list[float] = []
    cpu0 = None
    for k in range(ticks + WARMUP):
        n = len(got)
        sent = trigger(k)
        if not bench.spin_until(lambda n=n: len(got) > n, 2.0):
            continue
        if k == WARMUP:
            cpu0 = cpu_s(bench.child.pid)
        if k >= WARMUP:
            lat.append(got[n] - sent)
        bench.spin_until(lambda: False, 0.002)  # let stragglers land before the next tick
    cpu = (cpu_s(bench.child.pid) - cpu0) / ticks if cpu0 is not None else float("nan")
    return lat, cpu


def measure_clocked(argv: list[str], ticks: int, env: dict[str, str]) -> tuple[list[float], float]:
    """Controller or pass-through: range, then /clock; time clock-out to command-in."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float64

    from blimp_snn_ros.common import COMMAND_QOS, SENSOR_QOS, SETPOINT_QOS

    b = Bench(argv, env)
    try:
        got: list[float] = []
        stamp = lambda m: got.append(time.perf_counter())  # noqa: E731
        b.node.create_subscription(Float64, "motor_command", stamp, COMMAND_QOS)
        clock = b.node.create_publisher(Clock, "/clock", 10)
        rng = b.node.create_publisher(Range, "range", SENSOR_QOS)
        sp = b.node.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS)
        if not b.spin_until(lambda: b.node.count_subscribers("/clock") >= 1
                            and b.node.count_publishers("motor_command") >= 1, 30.0):  # fmt: skip
            raise SystemExit("the node under test did not come up")
        sp.publish(Float64(data=1.0))
        b.spin_until(lambda: False, 1.0)

        def tick(k: int) -> float:
            rng.publish(Range(range=0.5 + 0.001 * (k % 50)))
            b.spin_until(lambda: False, 0.002)  # the range lands before the tick is due
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(round((1.0 + 0.1 * (k + 1)) * 1e9), 10**9)
            sent = time.perf_counter()
            clock.publish(msg)
            return sent

        lat, cpu = reaction(b, ticks, tick, got)
        return lat, cpu
    finally:
        b.close()


def measure_motor(argv: list[str], ticks: int, env: dict[str, str]) -> tuple[list[float], float]:
    """Motor: command in, actuator_state out."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from blimp_snn_ros.common import COMMAND_QOS

    b = Bench(argv, env)
    try:
        got: list[float] = []
        stamp = lambda m: got.append(time.perf_counter())  # noqa: E731
        b.node.create_subscription(JointState, "actuator_state", stamp, COMMAND_QOS)
        cmd = b.node.create_publisher(Float64, "motor_command", COMMAND_QOS)
        if not b.spin_until(lambda: b.node.count_subscribers("motor_command") >= 1
                            and b.node.count_publishers("actuator_state") >= 1, 30.0):  # fmt: skip
            raise SystemExit("the motor node did not come up")
        b.spin_until(lambda: False, 1.0)

        def command(k: int) -> float:
            sent = time.perf_counter()
            cmd.publish(Float64(data=1.0 + 0.5 * (k % 2)))
            return sent

        return reaction(b, ticks, command, got)
    finally:
        b.close()


def measure_sim(argv: list[str], seconds: float, env: dict[str, str]) -> tuple[list[float], float]:
    """Sim at 10x: CPU per simulated second (and no latency: it reacts to nothing)."""
    from rosgraph_msgs.msg import Clock

    b = Bench(argv, env)
    try:
        t = [0.0]

        def on_clock(m: Clock) -> None:
            t[0] = m.clock.sec + m.clock.nanosec * 1e-9

        b.node.create_subscription(Clock, "/clock", on_clock, 10)
        if not b.spin_until(lambda: t[0] > 1.0, 30.0):
            raise SystemExit("the sim node did not come up")
        c0, s0 = cpu_s(b.child.pid), t[0]
        b.spin_until(lambda: False, seconds)
        return [], (cpu_s(b.child.pid) - c0) / max(t[0] - s0, 1e-9)
    finally:
        b.close()


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def controller_params(mode: str) -> list[str]:
    """``-p`` arguments of the controller; SNN modes get nets from the spec if none shipped."""
    params = ["-p", "use_sim_time:=true", "-p", f"mode:={mode}"]
    if mode in ("snn_pd", "pd_snn_i", "snn_full"):
        import numpy as np

        from blimp_snn_core.controllers import default_file
        from blimp_snn_core.netfile import ControllerFile
        from blimp_snn_core.spec import NetSpec

        tmp = Path(tempfile.mkdtemp())
        for kind, hidden, name in (("pd", "lif", "pd_file"), ("i", "iwta", "i_file")):
            if default_file(kind).exists():  # named explicitly: the shipped set may move
                params += ["-p", f"{name}:={default_file(kind)}"]
                continue
            spec = NetSpec.for_net(kind, hidden)
            f = ControllerFile(kind, spec, spec.random(np.random.default_rng(0)), 0.1)
            params += ["-p", f"{name}:={f.save(tmp / f'{kind}.json')}"]
    return params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--mode", default="pid", help="controller mode (snn modes build nets "
                    "from the parameter spec when no trained file is shipped)")  # fmt: skip
    ap.add_argument("--executors", default="events,single", help="comma list: events, single")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds per executor")
    ap.add_argument("--nodes", default="controller,pass-through,motor,sim")
    ap.add_argument("--sim-seconds", type=float, default=8.0, help="wall s of the sim probe")
    ap.add_argument("--baseline", action="store_true", help=argparse.SUPPRESS)
    a, _ros_args = ap.parse_known_args()  # the baseline child gets --ros-args too
    if a.baseline:
        passthrough()
    bindir = Path(sys.executable).parent
    targets: dict[str, tuple[Callable, list[str]]] = {
        f"controller ({a.mode})": (measure_clocked,
                                   [str(bindir / "controller"), "--ros-args",
                                    *controller_params(a.mode)]),
        "pass-through": (measure_clocked, [sys.executable, __file__, "--baseline", "--ros-args",
                                           "-p", "use_sim_time:=true"]),
        "motor": (measure_motor, [str(bindir / "motor"), "--ros-args", "-p",
                                  "use_sim_time:=true", "-p", "backend:=sim"]),
        "sim": (measure_sim, [str(bindir / "sim"), "--ros-args", "-p",
                              "real_time_factor:=10.0"]),
    }  # fmt: skip
    wanted = [n.strip() for n in a.nodes.split(",")]
    targets = {k: v for k, v in targets.items() if k.split(" ")[0] in wanted}
    executors = [e.strip() for e in a.executors.split(",")]
    load = os.getloadavg()[0]
    print(f"{a.ticks} ticks, {a.rounds} rounds per executor, {os.cpu_count()} CPUs, "
          f"load average {load:.2f} at start")  # fmt: skip
    res: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    for r in range(a.rounds):
        order = executors if r % 2 == 0 else executors[::-1]
        for name, (fn, argv) in targets.items():
            for ex in order:
                env = {**os.environ, "ROS_DOMAIN_ID": str(230 - os.getpid() % 20),
                       "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                       "BLIMP_SNN_EXECUTOR": ex}  # fmt: skip
                arg = a.sim_seconds if fn is measure_sim else a.ticks
                lat, cpu = fn(argv, arg, env)
                res.setdefault((name, ex), []).append(
                    (statistics.median(lat) if lat else float("nan"), pct(lat, 0.99), cpu)
                )
    print(f"{'node':<22} {'executor':<8} {'p50 ms':>8} {'p99 ms':>8} {'CPU ms':>8}"
          "   (CPU per tick; sim: per simulated s)")
    for name in targets:
        meds = {}
        for ex in executors:
            rows = res[(name, ex)]
            m = [statistics.median(x[i] for x in rows) for i in range(3)]
            meds[ex] = m
            print(f"{name:<22} {ex:<8} {1e3 * m[0]:>8.3f} {1e3 * m[1]:>8.3f} {1e3 * m[2]:>8.3f}")
        if {"events", "single"} <= set(meds):
            e, s = meds["events"], meds["single"]
            ratio = [x / y if y else float("nan") for x, y in zip(e, s, strict=True)]
            print(f"{'':<22} {'ev/sg':<8} {ratio[0]:>8.2f} {ratio[1]:>8.2f} {ratio[2]:>8.2f}")


if __name__ == "__main__":
    main()
