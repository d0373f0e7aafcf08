"""docker/compose.yaml and docker/Dockerfile cannot drift from the package.

No Docker engine runs here, so these files are checked against the code instead: every
command they run is a console script of setup.cfg (bare or through ``ros2 run blimp_snn_ros``),
every ``blimp-snn`` subcommand is registered, every params file exists in params/, every
``-p name:=value`` is a parameter of that node (params/<node>.yaml, or ROS's use_sim_time),
every COPY source exists, and the scenario's nodes are services. :func:`drift` returns the
problems; the last tests prove it finds them in broken copies.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import yaml
from compose_files import (
    COMPOSE,
    DOCKERFILE,
    NODE_SERVICES,
    PKG,
    ROOT,
    SHARE_PARAMS,
    dockerfile_instructions,
    entry_points,
    load_compose,
    service_argv,
)

from blimp_snn_ros.cli import SUBCOMMANDS

ROS_BUILTIN_PARAMS = {"use_sim_time"}
NON_PACKAGE_COMMANDS = {"python3", "ros2", "bash", "sh"}


def _node_params(node: str) -> set[str] | None:
    """Parameter names params/<node>.yaml gives the node (None: no such file)."""
    path = ROOT / "params" / f"{node}.yaml"
    if not path.is_file():
        return None
    data = yaml.safe_load(path.read_text())
    return set(data[node]["ros__parameters"])


def check_argv(argv: list[str], where: str, scripts: set[str]) -> list[str]:
    """Problems with one command line of ours (exec form, ``ros2 run`` already folded)."""
    problems: list[str] = []
    exe = argv[0]
    if exe not in scripts:
        known = ", ".join(sorted(scripts))
        return [f"{where}: {exe!r} is not a console script of setup.cfg ({known})"]
    if exe == "blimp-snn":
        sub = argv[1] if len(argv) > 1 else ""
        if sub not in SUBCOMMANDS:
            problems.append(f"{where}: blimp-snn has no subcommand {sub!r}")
    args = argv[1:]
    for k, a in enumerate(args):
        m = SHARE_PARAMS.match(a)
        if a.startswith("/") and "/share/" in a and "/params/" in a and not m:
            problems.append(f"{where}: {a!r} is not under share/{PKG}/params/")
        if m and not (ROOT / "params" / m["name"]).is_file():
            problems.append(f"{where}: params file {m['name']!r} is not in params/")
        if a == "-p" and k + 1 < len(args):
            name = args[k + 1].split(":=", 1)[0]
            known = _node_params(exe)
            if known is None:
                problems.append(f"{where}: -p {name} given to {exe!r}, which has no params file")
            elif name not in known | ROS_BUILTIN_PARAMS:
                problems.append(f"{where}: {exe} has no parameter {name!r} (params/{exe}.yaml)")
    if exe in NODE_SERVICES and "--params-file" in args:
        files = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--params-file"]
        if not any(f.endswith(f"/params/{exe}.yaml") for f in files):
            problems.append(f"{where}: {exe} is not given its own params/{exe}.yaml")
    return problems


def _fold(argv: list[str]) -> list[str]:
    return argv[3:] if argv[:3] == ["ros2", "run", PKG] else argv


def compose_drift(compose: dict[str, Any], scripts: set[str]) -> list[str]:
    problems: list[str] = []
    services = compose.get("services", {})
    for name in (*NODE_SERVICES, "check"):
        if name not in services:
            problems.append(f"compose: no {name!r} service")
    for name in services:
        argv = service_argv(compose, name)
        problems += check_argv(argv, f"compose service {name}", scripts)
        env = services[name].get("environment", {})
        if env.get("FASTDDS_BUILTIN_TRANSPORTS") != "UDPv4":
            problems.append(f"compose service {name}: FASTDDS_BUILTIN_TRANSPORTS is not UDPv4")
        if not str(env.get("ROS_DOMAIN_ID", "")).isdigit():
            problems.append(f"compose service {name}: no ROS_DOMAIN_ID")
    ids = {str(s.get("environment", {}).get("ROS_DOMAIN_ID")) for s in services.values()}
    if len(ids) != 1:
        problems.append(f"compose: services on different ROS_DOMAIN_IDs {sorted(ids)}")
    from blimp_snn_core.records.scenario import load_scenario

    scenario_files = {
        m["name"] for s in services for a in service_argv(compose, s)
        if (m := SHARE_PARAMS.match(a)) and m["name"].startswith("scenario")
    }  # fmt: skip
    if not scenario_files:
        problems.append("compose: no service reads a scenario file")
    for f in scenario_files:
        if (ROOT / "params" / f).is_file():
            for node in load_scenario(ROOT / "params" / f).nodes:
                if node not in services:
                    problems.append(f"compose: scenario node {node!r} has no service")
    return problems


def dockerfile_drift(path: Path, scripts: set[str]) -> list[str]:
    problems: list[str] = []
    instructions = dockerfile_instructions(path)
    if not any(i == "FROM" and a.startswith("ros:") for i, a in instructions):
        problems.append("Dockerfile: not based on ros:<distro>")
    for instr, args in instructions:
        if instr == "COPY":
            words = [w for w in args.split() if not w.startswith("--")]
            for src in words[:-1]:
                if not (ROOT / src).exists():
                    problems.append(f"Dockerfile: COPY source {src!r} does not exist")
        if instr == "RUN":
            for m in re.finditer(r"\bblimp-snn\s+([\w-]+)", args):
                if m[1].startswith("-"):
                    continue
                if m[1] not in SUBCOMMANDS:
                    problems.append(f"Dockerfile: blimp-snn has no subcommand {m[1]!r}")
            for m in re.finditer(r"lib/blimp_snn_ros/([\w-]+)", args):
                if m[1] not in scripts:
                    problems.append(f"Dockerfile: {m[1]!r} is not a console script")
            for m in re.finditer(r"import ([\w., \\]+)", args):
                for mod in re.split(r"[,\s\\]+", m[1]):
                    top = mod.split(".")[0]
                    if top in ("blimp_snn_ros", "blimp_snn_core"):
                        rel = Path(*mod.split("."))
                        if not ((ROOT / rel).with_suffix(".py").is_file()
                                or (ROOT / rel / "__init__.py").is_file()):  # fmt: skip
                            problems.append(f"Dockerfile: imports {mod}, which does not exist")
    entry = [a for i, a in instructions if i == "ENTRYPOINT"]
    if not entry or "/entrypoint.sh" not in entry[-1]:
        problems.append("Dockerfile: no /entrypoint.sh ENTRYPOINT")
    targets = {a.split()[-1] for i, a in instructions if i == "FROM" and " AS " in a.upper()}
    for t in ("onboard", "workstation"):
        if t not in targets:
            problems.append(f"Dockerfile: no {t!r} target")
    return problems


def test_compose_file_runs_only_what_the_package_has():
    assert compose_drift(load_compose(), entry_points()) == []


def test_dockerfile_copies_and_runs_only_what_the_package_has():
    assert dockerfile_drift(DOCKERFILE, entry_points()) == []


def test_compose_builds_the_dockerfile_and_shares_one_volume():
    compose = load_compose()
    for name, s in compose["services"].items():
        build = s.get("build", {})
        assert (COMPOSE.parent / build["context"] / build["dockerfile"]).resolve() == DOCKERFILE
        assert build["target"] in {"onboard", "workstation"}, name
        assert any(str(v).split(":")[1] == "/runs" for v in s["volumes"]), name


def test_the_entrypoint_sources_ros_and_the_install():
    text = (ROOT / "docker" / "entrypoint.sh").read_text()
    assert "source \"/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash\"" in text
    assert "source /ws/install/setup.bash" in text and 'exec "$@"' in text
    assert (ROOT / "docker" / "entrypoint.sh").stat().st_mode & 0o111


def test_deploy_docs_docker_section_uses_the_real_files():
    text = (ROOT / "docs" / "deploy.md").read_text()
    section = text.split("## Docker", 1)[1].split("\n## ", 1)[0]
    assert ("docker compose -f docker/compose.yaml up --abort-on-container-exit "
            "--exit-code-from check") in section  # fmt: skip
    assert "docker buildx build --platform linux/arm64" in section
    for line in re.findall(r"^(docker (?:buildx )?build .*)$", section, re.M):
        argv = shlex.split(line.rstrip("\\"))
        assert argv[argv.index("-f") + 1] == "docker/Dockerfile"
        assert argv[argv.index("--target") + 1] in {"onboard", "workstation"}


# -- the checker finds drift -----------------------------------------------------------------


def _broken(tmp_path: Path, old: str, new: str) -> dict[str, Any]:
    text = COMPOSE.read_text()
    assert old in text
    path = tmp_path / "compose.yaml"
    path.write_text(text.replace(old, new, 1))
    return yaml.safe_load(path.read_text())


@pytest.mark.parametrize(
    ("old", "new", "problem"),
    [
        ("command: [controller,", "command: [controllr,",
         "compose service controller: 'controllr' is not a console script"),
        ("[blimp-snn, check,", "[blimp-snn, chek,", "blimp-snn has no subcommand 'chek'"),
        ("params/motor.yaml", "params/motors.yaml", "params file 'motors.yaml' is not in params/"),
        ('"path:=/runs/scenario.mcap"', '"file:=/runs/scenario.mcap"',
         "recorder has no parameter 'file'"),
        ('FASTDDS_BUILTIN_TRANSPORTS: UDPv4', 'FASTDDS_BUILTIN_TRANSPORTS: SHM',
         "FASTDDS_BUILTIN_TRANSPORTS is not UDPv4"),
    ],
    ids=["renamed-executable", "renamed-subcommand", "missing-params-file", "unknown-parameter",
         "shared-memory"],
)  # fmt: skip
def test_the_checker_catches_a_broken_compose_file(tmp_path, old, new, problem):
    problems = compose_drift(_broken(tmp_path, old, new), entry_points())
    assert any(problem in p for p in problems), problems


def test_the_checker_catches_a_ros2_run_of_a_missing_executable(tmp_path):
    compose = _broken(tmp_path, "command: [motor,", "command: [ros2, run, blimp_snn_ros, motr,")
    assert any("'motr' is not a console script" in p for p in compose_drift(compose,
                                                                           entry_points()))


def test_the_checker_catches_a_broken_dockerfile(tmp_path):
    text = DOCKERFILE.read_text()
    broken = tmp_path / "Dockerfile"
    broken.write_text(
        text.replace("COPY blimp_snn_core ", "COPY blimp_core ")
        .replace("blimp-snn --help", "blimp-snn helpme")
        .replace("blimp_snn_ros.graph.check", "blimp_snn_ros.graph.checker")
    )
    problems = dockerfile_drift(broken, entry_points())
    assert "Dockerfile: COPY source 'blimp_core' does not exist" in problems
    assert "Dockerfile: blimp-snn has no subcommand 'helpme'" in problems
    assert "Dockerfile: imports blimp_snn_ros.graph.checker, which does not exist" in problems
