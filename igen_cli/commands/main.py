"""The ``igen`` command group. Commands are thin: parse -> load device -> compute -> render.

Library code raises :class:`~igen_cli.errors.IgenError`; this edge turns it into a one-line message
and an exit code, never a traceback: 1 for input igen rejects (a device or scenario file, a value out
of its physical range, an unwritable path), 2 for command-line usage errors (click's own: unknown
option, value outside an option's range), 3 for a computation that stopped (singular configuration,
solver failure). Commands document any further codes (``igen run``'s faults).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time

import click

from .. import __version__
from ..errors import IgenError, SingularityError
from ..model import jitcache
from ..report.console import message
from .hints import with_hint

EXIT_USER_ERROR = 1
EXIT_STOPPED = 3
"""A computation that stopped: singular configuration, solver failure, non-finite values."""
EXIT_USER_ABORT = 130
"""Ctrl-C (128 + SIGINT), every command."""


class IgenGroup(click.Group):
    """A click group that reports igen errors cleanly and imports a command's module on first use
    (:data:`LAZY_COMMANDS`)."""

    def get_command(self, ctx, cmd_name):
        if cmd_name not in self.commands:
            _load(cmd_name)
        return super().get_command(ctx, cmd_name)

    def list_commands(self, ctx):
        for name in LAZY_COMMANDS:
            if name not in self.commands:
                _load(name)
        return super().list_commands(ctx)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except SingularityError as exc:
            _report(exc)
            ctx.exit(EXIT_STOPPED)
        except IgenError as exc:
            _report(with_hint(exc))
            ctx.exit(EXIT_USER_ERROR)
        except OSError as exc:   # an output path that cannot be written, a full disk: the user's to fix
            where = f"{exc.filename}: " if exc.filename else ""
            _report(f"{where}{exc.strerror or exc}")
            ctx.exit(EXIT_USER_ERROR)
        except KeyboardInterrupt:   # Ctrl-C: the shell's 130, as igen run's (click would say "Aborted!", exit 1)
            message("stopped by the user (Ctrl-C); files already written are kept", label="user-abort")
            ctx.exit(EXIT_USER_ABORT)


def _report(text):
    message(text)


@click.group(cls=IgenGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="igen")
def cli():
    """igen: design, simulate, size, tune and drive hand-held inertia generators.

    \b
    Examples:
      igen simulate                      # the paper's Fig. 3 scenario on the default device (dgg)
      igen devices show flywheels --json
      igen plugins
    """


LAZY_COMMANDS = {"simulate": "simulate", "sweep": "sweep", "tune": "tune", "run": "run", "validate": "validate"}
"""Command name -> module of this package. A module is imported when its command is asked for
(``igen simulate`` does not import ``tune``'s or ``run``'s libraries; issue 14's cold start);
``igen --help`` imports them all to list them."""


def _load(name):
    module = LAZY_COMMANDS.get(name)
    if module is None:
        return
    try:
        __import__(f"{__package__}.{module}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{__package__}.{module}":
            raise


GROUP_NAMES = {"render": "rendering-law", "forward": "forward-dynamics", "integrator": "integrator",
               "bench": "bench-loop", "tree": "device-specialised rendering-law",
               "bench-tree": "device-specialised bench"}
"""The compile notice's name of each kernel group (:data:`igen_cli.model.jitcache.COMPILE_ESTIMATE_S`):
a command that compiles two groups says two different things, not "once" twice."""


@contextlib.contextmanager
def _compile_notice(group, estimate_s):
    """The one-time message while numba compiles igen's kernels (:mod:`igen_cli.model.jitcache`):
    on stderr, also when piped (stdout and ``--json`` stay clean); ``IGEN_QUIET_COMPILE=1``
    silences it."""
    begin = time.perf_counter()
    try:
        if os.environ.get("IGEN_QUIET_COMPILE"):
            yield
            return
        with _notice(group, estimate_s):
            yield
    finally:
        _COMPILES.append((begin, time.perf_counter()))


_COMPILES = []
"""``(start, end)`` (``time.perf_counter``) of every compile announced in this process (:func:`_compile_notice`)."""


def compile_seconds(since=float("-inf"), until=float("inf")) -> float:
    """Seconds of announced compiling between ``since`` and ``until`` (``time.perf_counter`` times):
    what a command's timing leaves out of the stage it happened in (a first run's 20-40 s of compile
    is not the washout design's or the evaluation's cost). The union of the intervals: a group
    compiled inside another counts once."""
    total, reach = 0.0, float("-inf")
    for a, b in sorted(_COMPILES):
        a = max(a, reach, since)
        b = min(b, until)
        if b > a:
            total += b - a
        reach = max(reach, a, b)
    return total


@contextlib.contextmanager
def _notice(group, estimate_s):
    """The notice's two halves on stderr (``compiling ...`` then ``done in``)."""
    name = GROUP_NAMES.get(group, group)
    nested = bool(_OPEN)                 # a group compiled inside another's notice (the bench's tree
    if nested:                           # kernels inside the bench loop's): on a line of its own
        _OPEN[-1][1] = True
    _stderr(("\n  " if nested else "") + f"compiling igen's {name} kernels, once: ~{estimate_s:g} s (more on a busy "
            "machine; later runs load them from the cache)...")
    start = time.perf_counter()
    _OPEN.append([group, False])
    try:
        yield
    finally:
        _, had_nested = _OPEN.pop()
        took = f"done in {time.perf_counter() - start:.1f} s\n"
        _stderr(f"  {name} kernels {took}" if had_nested else f" {took}")


_OPEN = []
"""The compile notices open now, ``[group, a notice opened inside it]`` (:func:`_compile_notice`)."""


def _stderr(text):
    try:
        sys.stderr.write(text)
        sys.stderr.flush()
    except (OSError, ValueError):   # a closed stderr must not stop the run
        pass


def _register():
    from . import devices, plugins  # noqa: F401  (commands attach themselves to cli)
    jitcache.set_reporter(_compile_notice)


_register()
