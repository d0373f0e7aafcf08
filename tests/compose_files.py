"""docker/compose.yaml and docker/Dockerfile as data, for the drift and scenario tests.

:func:`native_argv` turns a compose service's command into the same command on this machine:
the console script beside the test's interpreter, the params files from the repository's
``params/`` instead of the image's share dir, and ``/runs`` (the compose volume) as a folder
of the test's. Nothing else is rewritten, so the native run is the containers' run.
"""

from __future__ import annotations

import configparser
import re
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
PKG = "blimp_snn_ros"
SHARE_PARAMS = re.compile(r"^/\S*/share/blimp_snn_ros/params/(?P<name>[^/]+)$")
VOLUME = "/runs"
NODE_SERVICES = ("sim", "setpoint", "controller", "motor", "recorder")


def load_compose(path: Path = COMPOSE) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())


def entry_points() -> set[str]:
    """Console scripts setup.cfg installs (what `ros2 run blimp_snn_ros X` can run)."""
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    lines = cfg["options.entry_points"]["console_scripts"].strip().splitlines()
    return {line.split("=")[0].strip() for line in lines if line.strip()}


def service_argv(compose: dict[str, Any], service: str) -> list[str]:
    """A service's command as an argv list (exec form), ``ros2 run PKG X`` folded to ``X``."""
    cmd = compose["services"][service]["command"]
    argv = [str(a) for a in cmd] if isinstance(cmd, list) else str(cmd).split()
    if argv[:3] == ["ros2", "run", PKG]:
        argv = argv[3:]
    return argv


def native_argv(argv: list[str], runs: Path) -> list[str]:
    """The same command on this machine (see the module doc)."""
    out = [str(Path(sys.executable).parent / argv[0])]
    for a in argv[1:]:
        m = SHARE_PARAMS.match(a)
        if m:
            a = str(ROOT / "params" / m["name"])
        elif a == VOLUME or a.startswith(VOLUME + "/"):
            a = str(runs) + a[len(VOLUME) :]
        elif ":=" + VOLUME + "/" in a:
            a = a.replace(":=" + VOLUME, ":=" + str(runs), 1)
        out.append(a)
    return out


def dockerfile_instructions(path: Path = DOCKERFILE) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with continuation lines joined and comments dropped."""
    lines, buf = [], ""
    for raw in path.read_text().splitlines():
        if not buf and (not raw.strip() or raw.lstrip().startswith("#")):
            continue
        if raw.rstrip().endswith("\\"):
            buf += raw.rstrip()[:-1] + " "
            continue
        lines.append(buf + raw)
        buf = ""
    out = []
    for line in lines:
        word, _, rest = line.strip().partition(" ")
        out.append((word.upper(), rest.strip()))
    return out
