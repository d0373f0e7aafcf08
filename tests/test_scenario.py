"""The compose test, natively: the compose services' own commands, over real DDS, then `check`.

Each node service of docker/compose.yaml is started as a process with its command translated
by :func:`compose_files.native_argv` (console script of this .venv, params from params/, the
/runs volume as tmp_path) and the service's environment (UDPv4 as between containers), on a
private domain with discovery on localhost. The `check` service's command then conducts the
run and scores it against params/scenario.yaml: the one definition of the run and its
thresholds that the containers use too.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from compose_files import NODE_SERVICES, load_compose, native_argv, service_argv

pytest.importorskip("rclpy")
pytestmark = pytest.mark.slow

MAGIC = b"\x89MCAP0\r\n"


def _env(service: dict, domain: int) -> dict[str, str]:
    env = {**os.environ, **{k: str(v) for k, v in service.get("environment", {}).items()}}
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_compose_scenario_flies_and_passes_its_check_natively(tmp_path: Path) -> None:
    compose = load_compose()
    domain = 100 + os.getpid() % 50
    logs, procs = {}, {}
    t0 = time.monotonic()
    try:
        for name in NODE_SERVICES:
            argv = native_argv(service_argv(compose, name), tmp_path)
            logs[name] = open(tmp_path / f"{name}.log", "w")
            procs[name] = subprocess.Popen(
                argv, env=_env(compose["services"][name], domain), stdout=logs[name],
                stderr=subprocess.STDOUT,
            )  # fmt: skip
        check = subprocess.run(
            native_argv(service_argv(compose, "check"), tmp_path),
            env=_env(compose["services"]["check"], domain), capture_output=True, text=True,
            timeout=300,
        )  # fmt: skip
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = {n: p.wait(timeout=30) for n, p in procs.items()}
        for f in logs.values():
            f.close()
    wall = time.monotonic() - t0
    node_logs = "\n".join(f"--- {n}\n{(tmp_path / f'{n}.log').read_text()[-1500:]}"
                          for n in NODE_SERVICES)  # fmt: skip
    assert check.returncode == 0, check.stdout + check.stderr + node_logs
    assert "check passed" in check.stdout
    assert codes == dict.fromkeys(NODE_SERVICES, 0), node_logs  # clean SIGINT exits
    data = (tmp_path / "scenario.mcap").read_bytes()
    assert data.startswith(MAGIC) and data.endswith(MAGIC), "recorder did not finalise"
    assert (tmp_path / "scenario_check.json").is_file()
    print(check.stdout, f"\nwall time {wall:.1f} s")
