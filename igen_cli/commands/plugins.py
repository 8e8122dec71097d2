"""``igen plugins``: the device concepts that are installed, where each comes from, load errors."""

import click

from ..config.schema import describe
from ..registry import default_registry
from ..report.console import console, escape, print_json, table
from .main import cli


@cli.command("plugins")
@click.option("--schema", "show_schema", is_flag=True, help="Also print each concept's params keys.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON for scripts.")
def plugins_command(show_schema, as_json):
    """List device-concept plugins (entry-point group igen.concepts) and any that failed to load.

    A third-party concept named like a built-in is listed as a CONFLICT: the built-in keeps the
    name; a device file selects the plugin with concept: DISTRIBUTION:NAME.

    \b
    Examples:
      igen plugins
      igen plugins --schema
    """
    reg = default_registry()
    if as_json:
        print_json([{"name": e.name, "qualified_name": e.qualified, "source": e.source, "builtin": e.builtin,
                     "loaded": e.concept is not None, "description": e.description if e.concept else None,
                     "error": e.error, "conflict": e.conflict}
                    for e in reg.entries])
        return
    rows = [(e.name, e.description if e.concept else "-", e.source, e.status) for e in reg.entries]
    console.print(table("Device concepts", ["name", "description", "source", "status"], rows))
    if show_schema:
        for name, concept in reg.concepts.items():
            console.print(f"\n[bold]{escape(name)}[/bold] params:")
            for line in describe(concept.schema, "  "):
                console.print(line, markup=False)
