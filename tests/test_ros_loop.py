"""Over real DDS, between processes: the console scripts fly the blimp; blimp-snn sim end to end.

Each test gets its own ROS_DOMAIN_ID (from the pid and a counter), discovery on localhost only,
and the full inherited environment (the ROS wheels need LD_LIBRARY_PATH).
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Range  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from test_onboard import write_net  # noqa: E402

from blimp_snn_ros.common import COMMAND_QOS, SENSOR_QOS, SETPOINT_QOS  # noqa: E402

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parent.parent
_ids = itertools.count()
pytestmark = pytest.mark.slow


def domain() -> int:
    return 200 + (os.getpid() * 3 + next(_ids)) % 30


def env_for(dom: int) -> dict[str, str]:
    # PYTHONFAULTHANDLER: a node that hangs at exit dumps every thread's stack on SIGABRT
    return {**os.environ, "ROS_DOMAIN_ID": str(dom), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONFAULTHANDLER": "1"}  # fmt: skip


def start(exe: str, dom: int, *params: str) -> subprocess.Popen:
    argv = [str(BIN / exe), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return subprocess.Popen(argv, env=env_for(dom), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip


def stop(procs: list[subprocess.Popen], timeout_s: float = 20.0) -> list[int]:
    """SIGINT every node and collect its exit code and output (``p.output``), reading the
    pipe while waiting (``wait`` alone can deadlock on a full pipe). A node still running
    after ``timeout_s`` gets SIGABRT, which makes it print every thread's stack
    (``PYTHONFAULTHANDLER``), and the test fails with that stack, not a bare timeout."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes, hung = [], []
    for p in procs:
        try:
            p.output, _ = p.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGABRT)
            try:
                p.output, _ = p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.output, _ = p.communicate()
            hung.append(p)
        codes.append(p.returncode)
    if hung:
        pytest.fail("\n".join(f"{Path(p.args[0]).name} did not exit {timeout_s:g} s after "
                              f"SIGINT; its output and stacks:\n{p.output[-6000:]}"
                              for p in hung))  # fmt: skip
    return codes


class Probe:
    def __init__(self, dom: int, sim_time: bool = False) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=dom)
        self.node = rclpy.create_node("probe", context=self.ctx, parameter_overrides=[
            Parameter("use_sim_time", value=sim_time)])  # fmt: skip
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def spin_until(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
            if pred():
                return True
        return False

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def test_console_scripts_fly_the_blimp_to_the_setpoint_and_hold_it():
    # In lockstep (each tick waits for its command), so the figures are the loop's, not the
    # machine's: paced at 10x without it, a loaded 2-core machine (the whole suite running)
    # let the PID hold 1 m within 0.19 m instead of 0.15 (2026-12-17).
    dom = domain()
    probe = Probe(dom, sim_time=True)
    alt: list[tuple[float, float]] = []
    probe.node.create_subscription(
        PointStamped, "sim/altitude",
        lambda m: alt.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.point.z)),
        COMMAND_QOS,
    )  # fmt: skip
    procs = [
        start("sim", dom, "real_time_factor:=10.0", "initial_altitude_m:=0.5", "paused:=true",
              "lockstep:=true"),
        start("setpoint", dom, "use_sim_time:=true", "levels:=[0.5, 1.0]", "hold_s:=30.0"),
        start("controller", dom, "use_sim_time:=true", "mode:=pid"),
        start("motor", dom, "use_sim_time:=true", "backend:=sim"),
    ]
    try:
        from rclpy.parameter_client import AsyncParameterClient

        names = {"sim", "setpoint", "controller", "motor"}
        assert probe.spin_until(lambda: names <= set(probe.node.get_node_names()), 30.0)
        probe.spin_until(lambda: False, 1.0)  # let their topics match
        fut = AsyncParameterClient(probe.node, "sim").set_parameters(
            [Parameter("paused", value=False)]
        )
        assert probe.spin_until(fut.done, 10.0)
        assert probe.spin_until(lambda: bool(alt) and alt[-1][0] >= 60.0, timeout=60.0), (
            f"sim time reached {alt[-1][0] if alt else None}"
        )
    finally:
        codes = stop(procs)
        probe.close()
    t = np.array([a[0] for a in alt])
    h = np.array([a[1] for a in alt])
    late = h[(t > 45.0) & (t <= 60.0)]  # the last 15 s of the 1.0 m hold (sim started first)
    assert late.size > 50
    assert abs(late.mean() - 1.0) < 0.06 and np.abs(late - 1.0).max() < 0.15
    assert h[t > 32.0].max() > 0.95  # it climbed
    assert codes == [0, 0, 0, 0]  # SIGINT: clean exit 0 everywhere


def test_controller_script_with_snn_files_publishes_commands_from_another_process(tmp_path):
    dom = domain()
    pd, i = write_net(tmp_path, "pd", "lif"), write_net(tmp_path, "i", "iwta")
    proc = start("controller", dom, "mode:=snn_full", f"pd_file:={pd}", f"i_file:={i}")
    probe = Probe(dom)
    got: list[float] = []
    probe.node.create_subscription(Float64, "motor_command", lambda m: got.append(m.data),
                                   COMMAND_QOS)  # fmt: skip
    rng = probe.node.create_publisher(Range, "range", SENSOR_QOS)
    sp = probe.node.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS)
    feed = probe.node.create_timer(0.02, lambda: rng.publish(Range(range=0.6)))
    try:
        sp.publish(Float64(data=1.0))
        assert probe.spin_until(lambda: any(u != 0.0 for u in got), timeout=30.0), got[-5:]
    finally:
        probe.node.destroy_timer(feed)
        codes = stop([proc])
        out = proc.output
        probe.close()
    assert codes == [0], out
    assert "mode snn_full" in out


def test_controller_script_with_a_bogus_mode_exits_nonzero_naming_it():
    r = subprocess.run([str(BIN / "controller"), "--ros-args", "-p", "mode:=bogus"],
                       env=env_for(domain()), capture_output=True, text=True,
                       timeout=30)  # fmt: skip
    assert r.returncode == 2
    assert "'bogus' is not one of pid, pd, snn_pd, pd_snn_i, snn_full" in r.stderr


def _mcap_is_finalised(path: Path) -> bool:
    data = path.read_bytes()
    magic = b"\x89MCAP0\r\n"
    return data.startswith(magic) and data.endswith(magic) and len(data) > 1000


def _sim(out, *extra, env=None):
    return subprocess.run(
        [str(BIN / "blimp-snn"), "sim", "--steps", "0.5,1.0", "--hold", "15", "--speed", "10",
         "--out", str(out), "--domain-id", str(domain()), *extra],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip


def test_blimp_snn_sim_flies_the_shipped_snn_and_writes_mcap_and_png(tmp_path):
    r = _sim(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "NOTICE" not in r.stdout
    assert "overshoot cm" in r.stdout and "0.50->1.00" in r.stdout
    mcap, png = tmp_path / "sim_snn_full.mcap", tmp_path / "sim_snn_full.png"
    assert f"MCAP: {mcap}" in r.stdout and f"plot: {png}" in r.stdout
    assert _mcap_is_finalised(mcap)
    assert png.read_bytes().startswith(b"\x89PNG")


def test_blimp_snn_sim_falls_back_to_pid_with_a_notice_without_trained_nets(tmp_path):
    params = tmp_path / "params"
    shutil.copytree(ROOT / "params", params, ignore=shutil.ignore_patterns("snn_*.json"))
    r = _sim(tmp_path, env={**os.environ, "BLIMP_SNN_PARAMS": str(params)})
    assert r.returncode == 0, r.stdout + r.stderr
    assert "NOTICE: mode snn_full needs a trained controller" in r.stdout
    assert _mcap_is_finalised(tmp_path / "sim_pid.mcap")


def test_blimp_snn_sim_interrupted_ends_cleanly_with_a_valid_mcap(tmp_path):
    p = subprocess.Popen(
        [str(BIN / "blimp-snn"), "sim", "--mode", "pid", "--hold", "70", "--speed", "5",
         "--out", str(tmp_path), "--domain-id", str(domain())],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    lines = []
    for line in p.stdout:
        lines.append(line)
        if "flying" in line:
            break
    time.sleep(3.0)
    p.send_signal(signal.SIGINT)
    out = "".join(lines) + p.stdout.read()
    assert p.wait(timeout=60) == 130, out
    assert "interrupted at t =" in out
    assert _mcap_is_finalised(tmp_path / "sim_pid.mcap"), out


LOCKSTEP_STEPS = "0.5,1.0,0.5,1.0,0.5,1.0,0.5"
"""Three up and three down steps: the test compares each direction's mean (see below)."""


def _lockstep_steps(out: Path, speed: str) -> list:
    """Fly LOCKSTEP_STEPS (12 s holds) in lockstep at ``speed``; the recording's steps."""
    from blimp_snn_core.records.analyze import analyze_flight, cut_flight
    from blimp_snn_core.records.flights import load_flight

    r = subprocess.run(
        [str(BIN / "blimp-snn"), "sim", "--mode", "pid", "--lockstep", "--speed", speed,
         "--steps", LOCKSTEP_STEPS, "--hold", "12", "--out", str(out),
         "--domain-id", str(domain())],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    duration = 12.0 * len(LOCKSTEP_STEPS.split(","))
    # A held tick the loop does not answer within 1 s runs on (WARN, "(N timeouts)"). On a
    # slow 2-core machine under the suite, 3 of the 840 ticks once did (the controller's
    # command missing, mid-run; 2026-12-17): rclpy's EventsExecutor had called the tick's
    # timer twice and skipped the next (fixed: blimp_snn_ros/timers.py). Up to 1 % stays
    # allowed for a machine that stalls a node for over 1 s; the figures below must still
    # agree. None is the rule (docs/benchmarks.md).
    log = (out / "sim.log").read_text()
    timeouts = max((int(n) for n in re.findall(r"\((\d+) timeouts\)", log)), default=0)
    assert timeouts <= 0.01 * duration / 0.1, log[-2000:]
    return analyze_flight(cut_flight(load_flight(out / "sim_pid.mcap"), duration, 0.5)).steps


def test_lockstep_figures_do_not_depend_on_the_speed(tmp_path):
    """Paced time lets the loop's wall latency grow into simulated time with the factor;
    in lockstep each tick waits for its command, so 5x and unpaced fly the same steps."""
    slow = _lockstep_steps(tmp_path / "x5", "5")
    fast = _lockstep_steps(tmp_path / "x0", "0")
    dirs = ["hold"] + ["up", "down"] * 3
    assert [s.direction for s in slow] == [s.direction for s in fast] == dirs
    # Lockstep is not bit-deterministic: the range a tick reads can be one 20 ms sample
    # older or newer (range and /clock are different topics; their order of delivery is
    # not fixed). Single steps measured between 5x and unpaced, 6 pairs on a loaded
    # machine: up to 7.2 cm of down-step overshoot, and once 11.8 cm (a failed clean-clone
    # run), so each direction is compared by its mean over three steps. Paced 30x moved
    # the overshoot by up to 17 cm and the rise by ~3 s (docs/benchmarks.md).
    for direction in ("up", "down"):
        a = [s for s in slow if s.direction == direction]
        b = [s for s in fast if s.direction == direction]
        os_a, os_b = (np.mean([s.overshoot_m for s in x]) for x in (a, b))
        rise_a, rise_b = (np.mean([s.rise_time_s for s in x]) for x in (a, b))
        assert abs(os_a - os_b) < 0.07, (direction, a, b)
        assert abs(rise_a - rise_b) < 1.5, (direction, a, b)
