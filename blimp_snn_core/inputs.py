"""Checks every loader of a user's file shares: a number that fits a float, and a YAML file
read so that no content of it can raise anything but the project's error naming it.

Why one place: a JSON or YAML integer can be arbitrarily long (``math.isfinite`` and
``float`` raise OverflowError beyond the float range), a file may not be UTF-8, and PyYAML
raises ValueError on an integer of more than 4300 digits and RecursionError on deep
nesting; each loader used to meet these on its own (tests/test_bad_input_core.py).
"""

from __future__ import annotations

import errno
import math
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.errors import ConfigError


def is_finite_number(x: Any) -> bool:
    """A real number (not a bool) that fits a float: int, float or a numpy scalar of them."""
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


MAX_INPUT_BYTES = 256 * 1024 * 1024
"""The largest file a loader reads (a schedule of millions of steps is a few hundred MB)."""
_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
          (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))  # fmt: skip


def read_file_bytes(path: str | os.PathLike[str], *, regular_only: bool = False) -> bytes:
    """The bytes of a file, at most :data:`MAX_INPUT_BYTES` (``/dev/zero`` would fill the
    memory); a folder, or with ``regular_only`` anything but a regular file, is an OSError
    whose ``strerror`` says what it is. Why ``regular_only``: a FIFO set as a controller
    file at run time blocked the node's executor in the read for good, so it ignored SIGINT
    and stopped commanding; its open does not block here either. A command line may name
    a pipe (``--params <(...)``): without the flag, a pipe or device is read to its end."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) and (regular_only or stat.S_ISDIR(st.st_mode)):
            kind = next((k for test, k in _KINDS if test(st.st_mode)), "not a file")
            raise OSError(errno.EINVAL, f"not a regular file ({kind})")
        if st.st_size > MAX_INPUT_BYTES:
            raise OSError(errno.EFBIG, _too_large(st.st_size))
        os.set_blocking(fd, True)  # (a pipe's writer may be slower than this read)
        with os.fdopen(fd, "rb") as f:
            fd = -1
            data = f.read(MAX_INPUT_BYTES + 1)
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > MAX_INPUT_BYTES:
        raise OSError(errno.EFBIG, _too_large(len(data)))
    return data


def _too_large(size: int) -> str:
    return f"too large ({size} bytes or more; at most {MAX_INPUT_BYTES})"


def read_file_text(path: str | os.PathLike[str], *, regular_only: bool = False) -> str:
    """:func:`read_file_bytes` as UTF-8 text (UnicodeDecodeError if it is not)."""
    return read_file_bytes(path, regular_only=regular_only).decode("utf-8")


def check_regular_file(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be a file a running node loads (None: it can, or it does not
    exist, which the loader reports). ``os.stat`` does not block on a FIFO."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    if stat.S_ISREG(st.st_mode):
        return None
    kind = next((k for test, k in _KINDS if test(st.st_mode)), "not a file")
    return f"not a regular file ({kind})"


_FLOAT_WITH_EXPONENT = r"""^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"""
"""A number with an exponent (``2e-3``, ``1E6``, ``1.5e3``): YAML 1.2 and rcl read it as a
float; PyYAML's YAML 1.1 rules need a dot and a signed exponent, and read it as text."""
_LOADER: Any = None


def _loader() -> Any:
    """PyYAML's safe loader, with ``2e-3`` read as a float (built on first use: yaml is
    imported lazily). Why: the blimp, gains and schedule files refused ``2e-3`` as "not a
    finite number, got '2e-3'", while a params file read by rcl takes it; one rule for
    every file a user writes. Also ``1.5e3`` (PyYAML wants a sign: ``1.5e+3``). Nothing
    else changes: ``1000`` stays an integer, ``1e`` and ``e5`` text."""
    global _LOADER
    if _LOADER is None:
        import re

        import yaml

        class Loader(yaml.SafeLoader):
            def construct_mapping(self, node: Any, deep: bool = False) -> Any:
                """Refuse a key given twice in one mapping. Why: PyYAML keeps the last
                one without a word, so ``mass_kg: 0.25`` above ``mass_kg: 0.5`` flew 0.5."""
                seen: set[Any] = set()
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue  # (`<<: *anchor`: its keys may be overridden, by design)
                    key = self.construct_object(key_node, deep=deep)
                    try:
                        dup = key in seen
                        seen.add(key)
                    except TypeError:  # (an unhashable key: the base class names it)
                        continue
                    if dup:
                        raise yaml.constructor.ConstructorError(
                            "while constructing a mapping", node.start_mark,
                            f"found duplicate key {key!r}", key_node.start_mark)  # fmt: skip
                return super().construct_mapping(node, deep=deep)

        first = list("-+0123456789.")
        Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(_FLOAT_WITH_EXPONENT),
                                     first)  # fmt: skip
        _LOADER = Loader
    return _LOADER


def read_yaml(path: Path, error: type[ConfigError] = ConfigError, what: str = "file") -> Any:
    """The YAML document in ``path``; every way it cannot be read is ``error`` naming it
    (``what``: the message's word for the file, "cannot read {what}"). Numbers with an
    exponent and no dot (``2e-3``) are floats, as rcl reads them (:func:`_loader`)."""
    import yaml

    src = str(path)
    try:
        text = read_file_text(path)
    except UnicodeDecodeError as exc:
        raise error(src, None, f"not UTF-8 text (bad byte at offset {exc.start})") from None
    except OSError as exc:
        raise error(src, None, f"cannot read {what} ({exc.strerror or exc})") from None
    try:
        return yaml.load(text, Loader=_loader())  # (a SafeLoader subclass)
    except (yaml.YAMLError, ValueError) as exc:  # ValueError: an integer of > 4300 digits
        raise error(src, None, f"not valid YAML ({yaml_problem(exc)})") from None
    except RecursionError:
        raise error(src, None, "not valid YAML (nested too deeply)") from None


def yaml_problem(exc: BaseException) -> str:
    """PyYAML's error on one line: its problem and where (its own text spans several lines,
    with the offending line quoted and a caret under it)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if problem and mark is not None:
        context = getattr(exc, "context", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}"
        return f"{context + ': ' if context else ''}{problem} at {where}"
    return " ".join(str(exc).split())


def check_plot_path(flag: str, path: Path | str | None, *, make_folder: bool = False) -> None:
    """Refuse, before any work, a figure path matplotlib cannot write: an extension it has
    no writer for (its ValueError came only after the whole run), a folder, or a missing
    folder (``make_folder``: the command creates it). ``None``: no figure asked for; no
    extension: matplotlib's default format (png)."""
    if path is None:
        return
    from matplotlib.backend_bases import FigureCanvasBase

    p = Path(path)
    src = f"{flag} {p}"  # as the commands' other write errors: "--plot x.png: cannot write"
    kinds = FigureCanvasBase.get_supported_filetypes()
    ext = p.suffix.lstrip(".").lower()
    if ext and ext not in kinds:  # no extension: matplotlib writes savefig.format (png)
        raise ConfigError(src, None, "not a figure file matplotlib writes (use one of "
                          f".{', .'.join(sorted(kinds))}; .png is the usual)")  # fmt: skip
    if p.is_dir():
        raise ConfigError(src, None, "cannot write: it is a folder (name the figure file)")
    if not make_folder and not p.parent.is_dir():
        raise ConfigError(src, None, f"cannot write: its folder {p.parent} does not exist")
