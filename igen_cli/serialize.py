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
import orjson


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
    Every float is written as the shortest text that reads back to the same float64 (round-trip
    exact), ``nan`` and ``inf`` as such; lines end in ``\n``. A float matrix is formatted by orjson's
    compiled shortest-digits writer (``7.9e-6`` where ``repr`` writes ``7.9e-06``), 6-10 times
    Python's ``repr`` (0.02-0.05 s against 0.2-0.3 s for the 10k rows x 29 columns of a 10-s log's ``timeseries.csv``: at 1 kHz output
    ``repr`` alone capped ``igen simulate`` at ~35x real time); its rows holding a non-finite value,
    which JSON has no word for, are written with ``repr``, as the rows of cells are. The file is
    written beside the target and renamed over it, so an interrupted write never leaves half a file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")     # written aside, then renamed: a crash leaves the old file
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh, lineterminator="\n")
        out.writerow(columns)
        if isinstance(rows, np.ndarray) and rows.dtype.kind == "f" and rows.size:
            fh.flush()
            fh.buffer.write(_float_lines(rows.reshape(-1, 1) if rows.ndim == 1 else rows))
        elif isinstance(rows, np.ndarray) and rows.dtype.kind in "iub":
            out.writerows(rows.reshape(-1, 1).tolist() if rows.ndim == 1 else rows.tolist())
        elif not isinstance(rows, np.ndarray) or rows.size:
            out.writerows(rows.tolist() if isinstance(rows, np.ndarray) else rows)
    tmp.replace(path)


def _float_lines(matrix):
    """``matrix``'s rows as CSV lines (bytes), shortest round-trip digits: orjson's numpy writer
    (``[[a,b],[c,d]]`` -> ``a,b\\nc,d\\n``), with the rows that hold a nan or an inf, which it writes as
    ``null``, written again by ``repr``."""
    matrix = np.ascontiguousarray(matrix, dtype=np.float64)
    text = orjson.dumps(matrix, option=orjson.OPT_SERIALIZE_NUMPY)[2:-2].replace(b"],[", b"\n") + b"\n"
    bad = np.flatnonzero(~np.isfinite(matrix).all(axis=1))
    if bad.size:
        lines = text.split(b"\n")
        line = ",".join(["%r"] * matrix.shape[1])
        for i in bad.tolist():
            lines[i] = (line % tuple(matrix[i].tolist())).encode()
        text = b"\n".join(lines)
    return text


def write_json(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n")
