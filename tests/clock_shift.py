"""Step a child process's system clock (``tests/clockshift.c`` under LD_PRELOAD): test plumbing.

The shim adds the int64 nanoseconds in a file to CLOCK_REALTIME as the child reads it, and
takes them back out of its absolute realtime deadlines, so its timed waits keep their real
length: what an NTP step does to a process. Needs gcc (the tests that use it skip without).
"""

from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

HAVE_GCC = shutil.which("gcc") is not None


class ClockShift:
    """A built shim and its shift file (0 to start); :meth:`env` for the child."""

    def __init__(self, folder: Path) -> None:
        self.so, self.file = folder / "clockshift.so", folder / "clockshift.bin"
        subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-o", str(self.so),
                        str(Path(__file__).with_name("clockshift.c")), "-ldl", "-lpthread"],
                       check=True)  # fmt: skip
        self.step(0.0)

    def env(self) -> dict[str, str]:
        return {"LD_PRELOAD": str(self.so), "CLOCKSHIFT_FILE": str(self.file)}

    def step(self, seconds: float) -> None:
        """Set the child's system clock ``seconds`` off the real one (live)."""
        data = struct.pack("q", round(seconds * 1e9))
        if self.file.exists():
            with open(self.file, "r+b") as f:  # (in place: the child has it mmapped)
                f.write(data)
        else:
            self.file.write_bytes(data)


class ShiftedNode:
    """One of our nodes' console scripts under the shim, and a probe node in its namespace.

    >>> with ShiftedNode(tmp_path, "motor", "-p", "backend:=sim") as run:  # doctest: +SKIP
    ...     run.probe.create_subscription(...)
    ...     run.shift.step(-30.0)
    ...     run.spin(5.0, until=lambda: ...)
    """

    _count = 0

    def __init__(self, folder: Path, script: str, *ros_args: str) -> None:
        import os
        import sys

        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        ShiftedNode._count += 1
        self.shift = ClockShift(folder)
        domain = 100 + (os.getpid() + 7 * ShiftedNode._count) % 100
        ns = f"/{script}_step{os.getpid()}_{ShiftedNode._count}"
        self.proc = subprocess.Popen(
            [str(Path(sys.executable).parent / script), "--ros-args", "-r", f"__ns:={ns}",
             *ros_args],
            env={**os.environ, "ROS_DOMAIN_ID": str(domain), **self.shift.env()},
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.probe = rclpy.create_node("probe", namespace=ns, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.probe)

    def spin(self, seconds: float, until=lambda: False) -> bool:
        """Spin the probe for up to ``seconds`` (wall) or until ``until()``; its value."""
        import time

        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            self.executor.spin_once(timeout_sec=0.02)
        return bool(until())

    def __enter__(self) -> ShiftedNode:
        return self

    def __exit__(self, *exc: object) -> None:
        import rclpy

        self.executor.shutdown()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.proc.kill()  # (the shim can crash a process's teardown: not what is tested)
        self.proc.wait()
