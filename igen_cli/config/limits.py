"""Resource limits on everything a user controls the size of, in one table.

A hostile or mistaken input (a "billion laughs" YAML file, ``--rate 1e6 --duration 20``, a 10 GB
log named as a motion file) must end in a clear message in milliseconds, never in minutes of swapping
or a ``MemoryError`` traceback. Each limit is generous for real use and can be raised where a user
may really need more: environment variable ``IGEN_LIMIT_<NAME>`` (e.g. ``IGEN_LIMIT_SAMPLES=5e7``).
The README's "Limits" section lists them.
"""

from __future__ import annotations

import math
import os

from ..errors import IgenError

DEFAULTS = {
    "yaml_bytes": 1_000_000,
    # device, scenario files: a device file is a few kB; read no more than this
    "yaml_depth": 64,
    # nesting of mappings/sequences (a device's tree is < 10 deep)
    "yaml_aliases": 1_000,
    # alias uses (*name) in one document
    "yaml_nodes": 200_000,
    # nodes once aliases are expanded (the billion-laughs bound)
    "motion_bytes": 20_000_000,
    # a motion log (CSV), before reading it: ~ 500 k rows; read into memory as a whole
    "motion_samples": 500_000,
    # rows of a motion log: reading, the bad-sample checks and the smoothing (uniform grid,
    # Butterworth, quintic spline) are linear, ~10 us a row (3.6 s for 360 000 rows: 1 h at 100 Hz)
    "samples": 1_000_000,
    # time samples of one simulate output, sweep point or bench log (~1.5 kB of memory, ~0.5 kB of CSV each)
    "grid_points": 100_000,
    # points of one sweep (devices x ratios x params)
}

_HINTS = {
    "samples": "lower --rate or --duration",
    "motion_bytes": "cut the log to the part you need",
    "motion_samples": "cut or decimate the log",
    "grid_points": "use fewer --ratios/--param values",
}


class LimitError(IgenError, ValueError):
    """A size above one of the limits above; says the limit, the env var and a hint."""


def limit(name: str) -> int:
    """The limit ``name``, overridden by ``IGEN_LIMIT_<NAME>`` (a positive number) if set."""
    env = f"IGEN_LIMIT_{name.upper()}"
    text = os.environ.get(env)
    if text is None:
        return DEFAULTS[name]
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise LimitError(f"{env}={text!r}: expected a positive number")
    return int(value)


def check(name: str, value, what: str, hint: str | None = None):
    """Raise :class:`LimitError` if ``value`` exceeds the limit ``name`` (before any work is done)."""
    cap = limit(name)
    if value > cap:
        hint = hint or _HINTS.get(name)
        shown = f"{int(value):,}" if float(value).is_integer() and abs(value) < 1e15 else f"{value:.6g}"
        raise LimitError(f"{what} is {shown}, above the limit of {cap:,}"
                         f" ({hint + ', or ' if hint else ''}raise it with IGEN_LIMIT_{name.upper()})")


def check_file(path, name: str, what: str):
    """Refuse a file larger than the limit ``name`` before reading it (a log or YAML file named
    by mistake can be gigabytes). A file that cannot be stat-ed is left to the reader's own error."""
    try:
        size = os.stat(path).st_size
    except OSError:
        return
    cap = limit(name)
    if size > cap:
        hint = _HINTS.get(name)
        raise LimitError(f"{path}: {what} is {size} bytes, above the limit of {cap} bytes"
                         f" ({hint + ', or ' if hint else ''}raise it with IGEN_LIMIT_{name.upper()})")
