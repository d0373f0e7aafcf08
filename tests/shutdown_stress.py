"""Stop every node at random moments under sim-time traffic; count the unclean stops.

Each round starts the whole graph as console scripts on a private ROS domain: ``sim``
(unpaused, 5x real time: /clock at 500 Hz, range at 250 Hz), ``setpoint``, ``controller``
(``pid`` and ``snn_full`` in turn; ``--modes``), ``motor`` (sim backend), ``recorder`` and ``lidar``
(reading TFmini S frames at 100 Hz from a pty, in its own namespace so its range does not
mix with the simulator's). Once every node is on the graph, each one gets SIGINT or
SIGTERM (drawn) after a delay drawn uniformly from 0 to ``--window`` s, independently, so
nodes stop mid-callback, mid-publish, while their peers vanish, and in every order.

A stop is clean when the node exits 0 within ``STOP_TIMEOUT_S`` and its output holds no
``Traceback``; for the motor, also when the last ``actuator_state`` it sent says 0 V (the
zero-thrust promise). Usage::

    python tests/shutdown_stress.py --stops 300 [--seed 0] [--window 2.5]

Exit 0 when every stop was clean. ``tests/test_shutdown.py`` runs a 30-stop version.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

STOP_TIMEOUT_S = 15.0
START_TIMEOUT_S = 90.0
NODES = ("sim", "setpoint", "controller", "motor", "recorder", "lidar")


@dataclass
class Stop:
    round: int
    node: str
    signal: str
    delay_s: float
    code: int | None
    problem: str

    @property
    def clean(self) -> bool:
        return not self.problem


def tfmini_frame(dist_cm: int, strength: int = 1000, temp_raw: int = 2048 + 8 * 25) -> bytes:
    body = b"\x59\x59" + struct.pack("<HHH", dist_cm, strength, temp_raw)
    return body + bytes([sum(body) & 0xFF])


class FakeLidar:
    """A pty that streams valid TFmini S frames at 100 Hz and drains what the node writes."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        self.path = os.ttyname(self.slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        import select

        k = 0
        while not self._stop.is_set():
            try:
                if select.select([self.master], [], [], 0)[0]:
                    os.read(self.master, 1024)
                os.write(self.master, tfmini_frame(100 + k % 50))
            except OSError:
                return
            k += 1
            time.sleep(0.01)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def commands(mode: str, mcap: Path, lidar_port: str) -> dict[str, list[str]]:
    from blimp_snn_core.records.contract import RECORDED
    from blimp_snn_ros.graph.loop import exe

    def cmd(name: str, *params: str, sim_time: bool = True, extra: tuple[str, ...] = ()):
        out = [exe(name), "--ros-args", *extra]
        if sim_time:
            out += ["-p", "use_sim_time:=true"]
        for p in params:
            out += ["-p", p]
        return out

    return {
        "sim": cmd("sim", "real_time_factor:=5.0", "paused:=false", sim_time=False),
        "setpoint": cmd("setpoint", "schedule:=steps", "levels:=[0.5,1.5]", "hold_s:=3.0"),
        "controller": cmd("controller", f"mode:={mode}"),
        "motor": cmd("motor", "backend:=sim"),
        "recorder": cmd("recorder", f"path:={mcap}", "topics:=[" + ",".join(RECORDED) + "]"),
        "lidar": cmd("lidar", f"port:={lidar_port}", "frame_rate_hz:=100", sim_time=False,
                     extra=("-r", "__ns:=/stress_lidar")),
    }  # fmt: skip


def one_round(k: int, rng: random.Random, window_s: float, workdir: Path, log,
              modes: tuple[str, ...] = ("pid", "snn_full")) -> list[Stop]:  # fmt: skip
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from blimp_snn_ros.common import ACTUATOR_TOPIC, COMMAND_QOS, MOTOR_JOINT
    from blimp_snn_ros.graph.conductor import child_env

    domain = 1 + (os.getpid() + k) % 100 + 100
    env = {**child_env(domain), "PYTHONFAULTHANDLER": "1"}  # a hung node's stacks on SIGABRT
    mode = modes[k % len(modes)]
    lidar = FakeLidar()
    cmds = commands(mode, workdir / f"round{k}.mcap", lidar.path)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    mon = rclpy.create_node("stress_monitor", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(mon)
    efforts: list[float] = []

    def on_state(m: JointState) -> None:
        if MOTOR_JOINT in m.name:
            efforts.append(m.effort[list(m.name).index(MOTOR_JOINT)])

    mon.create_subscription(JointState, ACTUATOR_TOPIC, on_state, COMMAND_QOS)
    procs: dict[str, subprocess.Popen] = {}
    outs = {n: open(workdir / f"round{k}_{n}.log", "w+") for n in cmds}
    stops: list[Stop] = []
    try:
        for name, argv in cmds.items():
            procs[name] = subprocess.Popen(argv, env=env, stdout=outs[name],
                                           stderr=subprocess.STDOUT)  # fmt: skip
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            ex.spin_once(timeout_sec=0.05)
            names = set(mon.get_node_names())
            if names >= set(NODES) and efforts:
                break
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                why = f"exited during start-up ({procs[dead[0]].returncode})" if dead else (
                    f"not on the graph after {START_TIMEOUT_S:g} s: "
                    f"{sorted(set(NODES) - names)}")  # fmt: skip
                return [Stop(k, dead[0] if dead else "start-up", "-", 0.0, None, why)]
        t0 = time.monotonic()
        plan = sorted(
            (rng.uniform(0.0, window_s), name, rng.choice((signal.SIGINT, signal.SIGTERM)))
            for name in cmds
        )
        sent: dict[str, tuple[float, signal.Signals, float]] = {}
        for delay, name, sig in plan:
            while time.monotonic() - t0 < delay:
                ex.spin_once(timeout_sec=0.005)
            if procs[name].poll() is None:
                procs[name].send_signal(sig)
            sent[name] = (delay, sig, time.monotonic())
        motor_done_efforts: int | None = None
        while any(p.poll() is None for p in procs.values()):
            ex.spin_once(timeout_sec=0.02)
            if procs["motor"].poll() is not None and motor_done_efforts is None:
                motor_done_efforts = len(efforts)
            if all(time.monotonic() - sent[n][2] > STOP_TIMEOUT_S
                   for n, p in procs.items() if p.poll() is None):  # fmt: skip
                break
        ex.spin_once(timeout_sec=0.2)  # the last reliable messages
        for name, p in procs.items():
            delay, sig, _ = sent[name]
            problem = ""
            if p.poll() is None:  # hung: SIGABRT first, so its log shows every thread's stack
                p.send_signal(signal.SIGABRT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
                problem = f"did not exit within {STOP_TIMEOUT_S:g} s (stacks below)"
            outs[name].flush()
            outs[name].seek(0)
            text = outs[name].read()
            if not problem and p.returncode != 0:
                problem = f"exit code {p.returncode}"
            if not problem and "Traceback" in text:
                problem = "traceback in its output"
            if not problem and name == "motor" and (not efforts or efforts[-1] != 0.0):
                problem = f"last actuator_state effort {efforts[-1] if efforts else None} V"
            if problem:
                print(f"--- round {k} {name} ({sig.name} after {delay:.2f} s): {problem}\n"
                      f"{text[-3000:]}", file=log)  # fmt: skip
            stops.append(Stop(k, name, sig.name, delay, p.returncode, problem))
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        for f in outs.values():
            f.close()
        ex.shutdown()
        mon.destroy_node()
        rclpy.try_shutdown(context=ctx)
        lidar.close()
    return stops


def stress(stops: int, seed: int = 0, window_s: float = 2.5, log=sys.stderr,
           modes: tuple[str, ...] = ("pid", "snn_full")) -> list[Stop]:  # fmt: skip
    """Run rounds until at least ``stops`` node stops were made; return them all."""
    rng = random.Random(seed)
    out: list[Stop] = []
    with tempfile.TemporaryDirectory(prefix="blimp-stress-") as tmp:
        k = 0
        while len(out) < stops:
            out += one_round(k, rng, window_s, Path(tmp), log, modes)
            k += 1
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stops", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--window", type=float, default=2.5, help="stop delays drawn in [0, W] s")
    ap.add_argument("--modes", default="pid,snn_full",
                    help="controller modes, one per round in turn (snn_full needs shipped nets)")
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    res = stress(a.stops, a.seed, a.window, modes=tuple(a.modes.split(",")))
    bad = [s for s in res if not s.clean]
    by_node = {n: sum(1 for s in res if s.node == n) for n in NODES}
    print(f"{len(res)} stops in {time.monotonic() - t0:.0f} s "
          f"({', '.join(f'{n} {c}' for n, c in by_node.items())}); {len(bad)} unclean")  # fmt: skip
    for s in bad:
        print(f"  round {s.round} {s.node} {s.signal} after {s.delay_s:.2f} s: {s.problem}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
