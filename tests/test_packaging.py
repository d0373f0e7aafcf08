"""The repository is one ament_python ROS 2 package that colcon and pip both install."""

from __future__ import annotations

import configparser
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parent.parent
PKG = "blimp_snn_ros"


def test_package_xml_is_format_3_ament_python():
    pkg = parse_package(ROOT / "package.xml")
    assert pkg.package_format == 3
    assert pkg.name == PKG
    assert pkg.get_build_type() == "ament_python"
    assert "rclpy" in {d.name for d in pkg.exec_depends}


def test_setup_cfg_puts_scripts_where_ros2_run_looks():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{PKG}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{PKG}"
    assert (ROOT / "resource" / PKG).is_file()


def test_pip_install_provides_the_console_script():
    script = Path(sys.prefix) / "bin" / "blimp-snn"
    assert script.is_file(), "run `make test`: it installs the package into .venv"
    out = subprocess.run([script, "--help"], capture_output=True, text=True, check=True)
    assert "sim" in out.stdout


def source_files() -> list[Path]:
    """Tracked and untracked-but-not-ignored files, as a clean clone would have them."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-co", "--exclude-standard"],
            cwd=ROOT, capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        return [ROOT / line for line in out.splitlines() if (ROOT / line).is_file()]
    except (OSError, subprocess.CalledProcessError):
        skip = {".venv", ".git", "build", "install", "log", "__pycache__"}
        return [p for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.parts)]


@pytest.mark.parametrize("symlink", [False, True], ids=["install", "symlink-install"])
def test_colcon_build_installs_package_for_ros2_run(tmp_path, symlink):
    colcon = Path(sys.prefix) / "bin" / "colcon"
    if not colcon.exists():
        colcon = Path(shutil.which("colcon") or "colcon")
    src = tmp_path / "src" / PKG
    for f in source_files():
        dest = src / f.relative_to(ROOT)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dest)
    cmd = [str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths", "src"]
    if symlink:
        cmd.append("--symlink-install")
    env = {**os.environ, "COLCON_HOME": str(tmp_path / "colcon_home")}
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    prefix = tmp_path / "install" / PKG
    script = prefix / "lib" / PKG / "blimp-snn"
    assert script.is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PKG).exists()
    assert (prefix / "share" / PKG / "package.xml").exists()
    assert (prefix / "share" / PKG / "params" / "blimp.yaml").exists()
    site = next((prefix / "lib").glob("python3*/site-packages"), None)
    pypath = [str(site)] if site else []
    if symlink:
        pypath.append(str(tmp_path / "build" / PKG))  # develop mode: sources via build dir
    run_env = {**env, "PYTHONPATH": os.pathsep.join(pypath), "AMENT_PREFIX_PATH": str(prefix)}
    run_env.pop("BLIMP_SNN_PARAMS", None)
    probe = (
        "import blimp_snn_core, blimp_snn_ros\n"
        "from blimp_snn_core.resources import param_file\n"
        "print(blimp_snn_core.__file__); print(param_file('blimp.yaml'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=tmp_path, env=run_env,
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    assert str(tmp_path) in out[0], "imported the package from the colcon install"
    assert Path(out[1]).is_file()
