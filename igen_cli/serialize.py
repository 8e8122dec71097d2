"""Plain file serialization (base ring): JSON-safe values, ``write_csv``, ``write_json``.

No presentation dependency (rich, matplotlib), so every ring may write its result files with the
one CSV and JSON writer: the bench's session writes ``log.csv`` and ``summary.json`` through it, and
:mod:`igen_cli.report.outputs` re-exports it for the commands.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def to_jsonable(obj):
    """numpy arrays/scalars -> lists/floats, recursively; non-finite floats -> None (valid JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_csv(path, columns, matrix):
    """Header of column names, one row per sample, full precision (repr-exact floats)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, matrix, delimiter=",", header=",".join(columns), comments="", fmt="%.17g")


def write_json(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n")
