"""The ``igen`` command group. Commands are thin: parse -> load device -> compute -> render.

Library code raises :class:`~igen_cli.errors.IgenError`; this edge turns it into a one-line message
and an exit code (1: bad input or failed computation), never a traceback.
"""

from __future__ import annotations

import click

from .. import __version__
from ..errors import IgenError, SingularityError
from ..report.console import err_console

EXIT_USER_ERROR = 1
EXIT_SINGULAR = 3


class IgenGroup(click.Group):
    """A click group that reports igen errors cleanly."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except SingularityError as exc:
            err_console.print(f"[red]error:[/red] {exc}", markup=True, soft_wrap=True)
            ctx.exit(EXIT_SINGULAR)
        except IgenError as exc:
            err_console.print(f"[red]error:[/red] {click.style('', reset=False)}{exc}", markup=True,
                              soft_wrap=True)
            ctx.exit(EXIT_USER_ERROR)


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


def _register():
    from . import devices, plugins  # noqa: F401  (commands attach themselves to cli)
    for module in ("simulate", "sweep", "tune", "run"):
        try:
            __import__(f"{__package__}.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.{module}":
                raise


_register()
