"""Locate the shipped ``params/`` folder in a source tree, a pip install or a colcon install."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from blimp_snn_core.errors import ConfigError

PACKAGE = "blimp_snn_ros"
ENV_VAR = "BLIMP_SNN_PARAMS"


def params_dir() -> Path:
    """Return the folder holding the shipped parameter files.

    Search order: ``$BLIMP_SNN_PARAMS``; ``params/`` beside the source tree (editable
    install, colcon ``--symlink-install``); ``<prefix>/share/blimp_snn_ros/params``
    (pip or colcon install, where setup.cfg's ``data_files`` put them).
    """
    candidates: list[Path] = []
    if os.environ.get(ENV_VAR):
        candidates.append(Path(os.environ[ENV_VAR]))
    candidates.append(Path(__file__).resolve().parent.parent / "params")
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / "params")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / PACKAGE / "params")
    for c in candidates:
        if c.is_dir():
            return c
    raise ConfigError(
        "params/",
        None,
        "shipped parameter folder not found; looked in "
        + ", ".join(str(c) for c in candidates)
        + f"; set {ENV_VAR} to the folder",
    )


def param_file(name: str) -> Path:
    """Path of one shipped parameter file, e.g. ``param_file("blimp.yaml")``."""
    return params_dir() / name
