"""``igen plugins``: the device concepts that are installed, where each comes from, load errors."""

import click

from ..config.schema import describe
from ..registry import default_registry
from ..report.console import console, print_json, table
from .main import cli


@cli.command("plugins")
@click.option("--schema", "show_schema", is_flag=True, help="Also print each concept's params keys.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON for scripts.")
def plugins_command(show_schema, as_json):
    """List device-concept plugins (entry-point group igen.concepts) and any that failed to load.

    \b
    Examples:
      igen plugins
      igen plugins --schema
    """
    reg = default_registry()
    if as_json:
        print_json([{"name": e.name, "source": e.source, "loaded": e.concept is not None,
                     "description": e.concept.description if e.concept else None, "error": e.error}
                    for e in reg.entries])
        return
    rows = [(e.name, e.concept.description if e.concept else "-", e.source,
             "ok" if e.concept else f"FAILED: {e.error}") for e in reg.entries]
    console.print(table("Device concepts", ["name", "description", "source", "status"], rows))
    if show_schema:
        for name, concept in reg.concepts.items():
            console.print(f"\n[bold]{name}[/bold] params:")
            for line in describe(concept.schema, "  "):
                console.print(line, markup=False)
