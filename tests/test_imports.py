"""Import hygiene: the core never imports ROS; the onboard controller path is numpy only."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import blimp_snn_core

FORBIDDEN_ROS = ("rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "rosidl_runtime_py")


def loaded_after(code: str) -> set[str]:
    """Top-level module names loaded by ``code`` in a fresh interpreter."""
    probe = code + "\nimport sys\nprint(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    ).stdout
    return set(out.split())


def test_no_core_module_imports_ros():
    names = [m.name for m in pkgutil.walk_packages(blimp_snn_core.__path__, "blimp_snn_core.")]
    assert "blimp_snn_core.population.numba_backend" in names
    loaded = loaded_after("\n".join(f"import {n}" for n in names))
    assert loaded.isdisjoint(FORBIDDEN_ROS), loaded & set(FORBIDDEN_ROS)


def test_onboard_controller_path_loads_neither_ros_torch_nor_numba():
    code = (
        "import blimp_snn_core.controllers\n"
        "import blimp_snn_core.population\n"  # the dispatcher alone stays light too
    )
    loaded = loaded_after(code)
    assert "numpy" in loaded
    for heavy in ("torch", "numba", "evotorch", "rclpy", "ray"):
        assert heavy not in loaded, f"{heavy} imported by the controller path"
