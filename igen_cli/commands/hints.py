"""What to tell a user to do next (CLI text, kept out of the library)."""

from __future__ import annotations

from pathlib import Path

from ..device import builtin_devices
from ..errors import MissingTuningError


def builtin_name(device):
    """The built-in device name whose shipped file ``device`` was loaded from, else None."""
    try:
        here = Path(device.path).resolve()
    except (TypeError, OSError):
        return None
    return next((n for n, p in builtin_devices().items() if Path(p).resolve() == here), None)


def tune_hint(device) -> str:
    """How to get a ``tuning:`` section: a copy for a built-in device (its shipped file stays as
    it is), ``--write`` for the user's own file."""
    name = builtin_name(device)
    if name is not None:
        return (f"run `igen tune {name} --out my-{name}.yaml` first and use my-{name}.yaml "
                f"(the built-in device file is not overwritten)")
    return f"run `igen tune {device.path} --write` (or `--out FILE`) first"


def with_hint(exc):
    """The message of ``exc`` with the next step a user can take, where igen knows one."""
    if isinstance(exc, MissingTuningError):
        return f"{exc}; {tune_hint(exc.device)}"
    return exc
