"""Terminal output shared by the commands: one rich console, JSON for scripts, number formats."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
from rich.console import Console
from rich.markup import escape as _rich_escape
from rich.table import Table

from ..serialize import to_jsonable  # noqa: F401 (re-exported)


def _width(stream):
    """Rich wraps at 80 columns when output is not a terminal; tables piped to a file or a pager
    would be truncated, so they get a wide page unless COLUMNS says otherwise."""
    if stream.isatty() or "COLUMNS" in os.environ:
        return None
    return 200


console = Console(highlight=False, width=_width(sys.stdout))
err_console = Console(stderr=True, highlight=False, width=_width(sys.stderr))


def live_progress(as_json=False) -> bool:
    """Whether a command shows rich progress bars: on a terminal, and not with ``--json`` (off a
    terminal a transient bar draws nothing but leaves a blank line on stderr)."""
    return err_console.is_terminal and not as_json


def escape(value) -> str:
    """``value`` as text that rich prints literally: every user-supplied string (a file name such as
    ``neg[bold]mass.yaml``, a CSV header ``[ns]``, an error message quoting either) goes through
    here or through :func:`table` / :func:`message`, which call it, so no bracket is taken for markup."""
    return _rich_escape(str(value))


def message(text, label="error", style="red"):
    """A one-line ``label: text`` on stderr (errors, warnings, faults); ``text`` is escaped."""
    err_console.print(f"[{style}]{label}:[/{style}] {escape(text)}", soft_wrap=True, highlight=False)


def dumps(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2)


def print_json(obj):
    """Plain JSON on stdout (no rich markup, so scripts can parse it)."""
    print(dumps(obj))


def fmt(value, digits=4) -> str:
    """Compact engineering format for tables."""
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    value = float(value) + 0.0   # + 0.0 turns -0.0 into 0.0
    if not np.isfinite(value):
        return str(value)
    return f"{value:.{digits}g}"


def table(title, columns, rows) -> Table:
    """A rich table; the title, the column names and every cell are escaped (they hold file names,
    motor names, error messages)."""
    t = Table(title=escape(title), title_justify="left")
    rows = list(rows)
    for k, c in enumerate(columns):
        numeric = bool(rows) and all(isinstance(r[k], (int, float, np.number)) or r[k] is None for r in rows)
        t.add_column(escape(c), justify="right" if numeric else "left")
    for r in rows:
        t.add_row(*[escape(fmt(v)) for v in r])
    return t
