"""Plain file serialization (base ring): JSON-safe values, ``write_csv``, ``write_json``.

No presentation dependency (rich, matplotlib), so every ring may write its result files with the
one CSV and JSON writer: the bench's session writes ``log.csv`` and ``summary.json`` through it, and
:mod:`igen_cli.report.outputs` re-exports it for the commands.
"""

from __future__ import annotations

import csv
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


def write_csv(path, columns, rows):
    """The one CSV writer of igen (``timeseries.csv``, ``log.csv``, ``sweep.csv``).

    Parameters
    ----------
    path : str or pathlib.Path
        The file; its folder is made if missing.
    columns : sequence of str
        The header: column names, in order (public interface: README).
    rows : numpy.ndarray or iterable of sequences
        A 2-D numeric array (one row per sample; a 1-D array is one column) or rows of cells.
        A cell is a number, a string (quoted if it holds a comma, a quote or a newline) or
        ``None`` (an empty cell).

    Notes
    -----
    Floats are written with ``repr``: the shortest text that reads back to the same float64
    (round-trip exact), ``nan`` and ``inf`` as such. Lines end in ``\n``. The file is written beside
    the target and renamed over it, so an interrupted write never leaves half a file. One writer, one format:
    the timeseries and the bench log were ``%.17g`` and the sweep ``repr`` before they shared
    this one; the values read back are bit-identical either way.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")     # written aside, then renamed: a crash leaves the old file
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh, lineterminator="\n")
        out.writerow(columns)
        if isinstance(rows, np.ndarray) and rows.dtype.kind in "fiub":
            # numbers need no quoting: the same text as csv.writer's (str(float) is repr), one
            # "%r,%r,...\n" % row a line (1.4x csv.writer's speed with ",".join(map(repr)); the
            # format string another 1.4x: 0.24 s against 0.34 s for 10k rows of 40 floats)
            matrix = rows.reshape(-1, 1) if rows.ndim == 1 else rows
            line = ",".join(["%r"] * matrix.shape[1]) + "\n"
            fh.writelines(line % tuple(row) for row in matrix.tolist())
        else:
            out.writerows(rows.tolist() if isinstance(rows, np.ndarray) else rows)
    tmp.replace(path)


def write_json(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n")
