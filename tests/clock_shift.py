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
