"""Click parameter types shared by the commands."""

import math
from pathlib import Path

import click

from ..errors import IgenError


class FiniteRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN and infinities (FloatRange lets NaN through,
    since every comparison with NaN is false)."""

    def convert(self, value, param, ctx):
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number in the range {self._describe_range()}.", param, ctx)
        return rv


class OutDir(click.Path):
    """An output directory, checked when the command line is parsed, before any work: ``""`` is
    refused (it would silently mean the current directory), and the directory is created and
    probed with a temporary file, so a read-only place or a file in the way fails in milliseconds
    rather than after the computation (exit 1, the documented code for an unwritable path)."""

    def __init__(self):
        super().__init__(file_okay=False, path_type=Path)

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not value.strip():
            self.fail("an empty path is not an output directory (give e.g. --out .)", param, ctx)
        path = super().convert(value, param, ctx)
        _probe(path, value)
        return path


class OutFile(click.Path):
    """An output file, checked when the command line is parsed (as :class:`OutDir`): its folder is
    created and probed with a temporary file, and a directory in its place is refused, so
    ``igen tune --out a-file/x.yaml`` fails at once, not after the design (exit 1)."""

    def __init__(self):
        super().__init__(dir_okay=False, path_type=Path)

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not value.strip():
            self.fail("an empty path is not an output file", param, ctx)
        path = super().convert(value, param, ctx)
        _probe(path.parent, value)
        return path


def _probe(folder, value):
    """Make ``folder`` and write a temporary file in it; an unwritable place is input igen rejects
    (exit 1, like any I/O error), said with :func:`_why`."""
    import tempfile
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise IgenError(f"--out {value}: cannot write there: {_why(folder, exc)}") from None


def _why(folder, exc):
    """The reason an output folder cannot be made: a file in the way said as such ("File exists"
    is what mkdir says)."""
    for p in (folder, *folder.parents):
        if p.exists() and not p.is_dir():
            return f"{p} is a file, not a folder"
    return exc.strerror or str(exc)
