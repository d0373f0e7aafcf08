"""Report values as strict JSON: NaN and infinities as null, numpy and paths as plain values.

Why one helper: Python's ``json`` writes ``NaN`` and ``Infinity``, which strict parsers
(jq, browsers, most languages) refuse, and every report here has figures that can be
undefined (a step that never settles, a pulse read shorter than a tick). ``analyze``,
``validate`` and ``inspect`` each made their own conversion, and ``inspect --json`` had none.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(x: Any) -> Any:
    """``x`` with every non-finite float as None, numpy values as Python ones, paths as str."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    return x


def dumps(x: Any, **kwargs: Any) -> str:
    """Strict JSON text of :func:`jsonable` ``(x)`` (``json.dumps``'s keywords pass on)."""
    return json.dumps(jsonable(x), allow_nan=False, **kwargs)
