"""Range-in to command-out latency through the controller node, and its CPU per tick.

    .venv/bin/python benchmarks/ros_latency.py [--ticks 300] [--mode pid|snn_full]

The controller node runs in a child process (as deployed) on simulated time; this process
publishes /clock and, for each tick, a fresh range, then advances the clock to the tick and
times the wall interval from publishing the clock to receiving the motor command. That is
the node's whole reaction: DDS delivery both ways, the executor waking on the clock, the
control law, publishing. The baseline, measured in the same run, is a pass-through: the
same round trip through a node that answers each /clock with a Float64 and computes
nothing (``--baseline`` mode of this script), so the difference is the controller's own
cost. CPU per tick is the child's user+system time (from /proc) over the ticks.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def passthrough() -> None:
    """A node that answers every /clock it sees with one Float64 on motor_command."""
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from blimp_snn_ros.common import COMMAND_QOS, COMMAND_TOPIC, run

    class Echo(Node):
        def __init__(self) -> None:
            super().__init__("echo")
            pub = self.create_publisher(Float64, COMMAND_TOPIC, COMMAND_QOS)
            self.create_subscription(Clock, "/clock", lambda m: pub.publish(Float64()), 10)

    del rclpy
    sys.exit(run(Echo))


def measure(argv: list[str], ticks: int, env: dict[str, str]) -> tuple[list[float], float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float64

    from blimp_snn_ros.common import COMMAND_QOS, SENSOR_QOS, SETPOINT_QOS

    child = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("bench", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got: list[float] = []
    node.create_subscription(Float64, "motor_command", lambda m: got.append(time.perf_counter()),
                             COMMAND_QOS)  # fmt: skip
    clock = node.create_publisher(Clock, "/clock", 10)
    rng = node.create_publisher(Range, "range", SENSOR_QOS)
    sp = node.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS)

    def spin_until(pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.001)
            if pred():
                return True
        return False

    def publish_clock(t: float) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(round(t * 1e9), 1_000_000_000)
        clock.publish(msg)

    try:
        if not spin_until(lambda: node.count_subscribers("/clock") >= 1
                          and node.count_publishers("motor_command") >= 1, 30.0):  # fmt: skip
            raise SystemExit("the node under test did not come up")
        sp.publish(Float64(data=1.0))
        spin_until(lambda: False, 1.0)
        lat: list[float] = []
        cpu0 = None
        t = 1.0
        for k in range(ticks + 20):
            t = round(t + 0.1, 6)
            rng.publish(Range(range=0.5 + 0.001 * (k % 50)))
            spin_until(lambda: False, 0.002)  # the range lands before the tick is due
            n = len(got)
            sent = time.perf_counter()
            publish_clock(t)
            if not spin_until(lambda n=n: len(got) > n, 2.0):
                continue
            if k == 20:
                cpu0 = cpu_s(child.pid)
            if k >= 20:
                lat.append(got[n] - sent)
        cpu = (cpu_s(child.pid) - cpu0) / ticks if cpu0 is not None else float("nan")
    finally:
        child.terminate()
        child.wait(timeout=10)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return lat, cpu


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--mode", default="pid", help="controller mode (snn modes build nets "
                    "from the parameter spec when no trained file is shipped)")  # fmt: skip
    ap.add_argument("--baseline", action="store_true", help=argparse.SUPPRESS)
    a, _ros_args = ap.parse_known_args()  # the baseline child gets --ros-args too
    if a.baseline:
        passthrough()
    env = {**os.environ, "ROS_DOMAIN_ID": str(230 - os.getpid() % 20),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}  # fmt: skip
    bindir = Path(sys.executable).parent
    params = ["-p", "use_sim_time:=true", "-p", f"mode:={a.mode}"]
    if a.mode in ("snn_pd", "pd_snn_i", "snn_full"):
        import numpy as np

        from blimp_snn_core.controllers import default_file
        from blimp_snn_core.netfile import ControllerFile
        from blimp_snn_core.spec import NetSpec

        tmp = Path(tempfile.mkdtemp())
        for kind, hidden, name in (("pd", "lif", "pd_file"), ("i", "iwta", "i_file")):
            if default_file(kind).exists():
                continue
            spec = NetSpec.for_net(kind, hidden)
            f = ControllerFile(kind, spec, spec.random(np.random.default_rng(0)), 0.1)
            params += ["-p", f"{name}:={f.save(tmp / f'{kind}.json')}"]
    runs = {
        "controller node": [str(bindir / "controller"), "--ros-args", *params],
        "pass-through node (baseline)": [sys.executable, __file__, "--baseline", "--ros-args",
                                         "-p", "use_sim_time:=true"],
    }
    print(f"range -> motor_command round trip, {a.ticks} ticks, mode {a.mode}, "
          f"{os.cpu_count()} CPUs")  # fmt: skip
    print(f"{'node':<30} {'p50 ms':>8} {'p99 ms':>8} {'CPU/tick ms':>12}")
    for name, argv in runs.items():
        lat, cpu = measure(argv, a.ticks, env)
        print(f"{name:<30} {1e3 * statistics.median(lat):>8.3f} {1e3 * pct(lat, 0.99):>8.3f} "
              f"{1e3 * cpu:>12.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
