"""The rings (docs/architecture.md) as import-linter contracts (pyproject.toml, [tool.importlinter]).

Runs ``lint-imports`` on the installed package: an import that crosses a ring upwards, a cycle
between rings, or a forbidden third-party import (click in library code, yaml in the model) fails
CI. Function-level (lazy) imports are analysed too."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_import_contracts_are_kept():
    r = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                        "sys.exit(lint_imports_command())", "--no-cache"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout
