"""Reading what ``igen run`` left behind, for offline analysis (``igen validate``).

A run directory holds ``log/`` (the crash-safe binary log, :mod:`igen_cli.bench.log`), ``log.csv``
(the same samples) and ``summary.json``; an experiment directory holds one such directory per run
(``video/``, ``fig7-1It/``...). A CSV written by other tools is read too if its header uses igen's
log column names (``t, phase, gyro_x..z, q1..qn, i1..in, tau_ft_x..z``; see the README).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import IgenError
from .log import COLUMNS, read_log_dict


def find_runs(path) -> list[Path]:
    """The run directories (or the one log file) at ``path``."""
    p = Path(path)
    if not p.exists():
        raise IgenError(f"{p}: no such run directory or log file")
    if p.is_file():
        return [p]
    if (p / "log" / COLUMNS).exists() or (p / "log.csv").exists() or (p / COLUMNS).exists():
        return [p]
    subs = sorted(d for d in p.iterdir() if d.is_dir() and ((d / "log" / COLUMNS).exists() or (d / "log.csv").exists()))
    if not subs:
        raise IgenError(f"{p}: neither a run directory (log/ or log.csv) nor an experiment directory holding runs")
    return subs


def load_run(path) -> tuple[dict, dict | None]:
    """``({column: array}, summary.json or None)`` of a run directory, a log directory or a CSV."""
    p = Path(path)
    summary = None
    if p.is_dir():
        if (p / "summary.json").exists():
            try:
                summary = json.loads((p / "summary.json").read_text())
            except (OSError, ValueError) as exc:
                raise IgenError(f"{p / 'summary.json'}: not readable ({exc})") from None
        if (p / COLUMNS).exists():
            return read_log_dict(p), summary
        if (p / "log" / COLUMNS).exists():
            return read_log_dict(p / "log"), summary
        p = p / "log.csv"
    return read_csv(p), summary


def read_csv(path) -> dict:
    p = Path(path)
    try:
        with open(p) as fh:
            header = fh.readline().strip().split(",")
        data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise IgenError(f"{p}: not a readable CSV log ({exc})") from None
    if data.shape[1] != len(header):
        raise IgenError(f"{p}: {len(header)} header names but {data.shape[1]} columns")
    return {c.strip(): data[:, k] for k, c in enumerate(header)}
