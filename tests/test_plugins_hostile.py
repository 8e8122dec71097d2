"""Hostile third-party plugins: installed as real entry points (a ``*.dist-info`` on PYTHONPATH) and
run through the real CLI in a subprocess, since the failure modes (``SystemExit`` at import, a
shadowed built-in) only show with the entry-point machinery and a fresh process."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from igen_cli.concepts import Concept
from igen_cli.device import builtin_devices, load_device
from igen_cli.errors import DeviceFileError
from igen_cli.registry import Registry, _entry

GOOD = '''
from igen_cli.concepts import Concept
from igen_plugins.dgg import DoubleGimbalGyroscope


class FakeDgg(DoubleGimbalGyroscope):
    description = "third-party dgg"
'''


def _install(root, dist, module, source, entry_points):
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{dist.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[igen.concepts]\n" + "".join(f"{k} = {v}\n" for k, v in entry_points.items()))


def _igen(root, *args, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-c", "from igen_cli.commands.main import cli; cli()", *args],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


@pytest.mark.parametrize("raise_", ["SystemExit(0)", "KeyboardInterrupt()", "BaseException('boom')",
                                    "MemoryError()", "RecursionError()"])
def test_plugin_raising_anything_at_import_is_reported_and_the_cli_works(tmp_path, raise_):
    _install(tmp_path, "igen-evil", "igen_evil", f"raise {raise_}\n", {"evil": "igen_evil:Evil"})
    out = _igen(tmp_path, "plugins", "--json")
    assert out.returncode == 0, out.stderr
    entries = {e["name"]: e for e in json.loads(out.stdout)}
    assert entries["evil"]["loaded"] is False
    assert raise_.split("(")[0] in entries["evil"]["error"]
    assert entries["dgg"]["loaded"] is True
    out = _igen(tmp_path, "devices", "show", "dgg", "--json")       # every other command still works
    assert out.returncode == 0 and json.loads(out.stdout)["concept"] == "dgg", out.stderr


def test_plugin_exiting_in_build_is_a_located_error(tmp_path):
    _install(tmp_path, "igen-exit", "igen_exit", GOOD + '''

from igen_cli.config.schema import Mapping


class Exits(FakeDgg):
    name = "exits"
    schema = Mapping({})

    def build(self, params):
        raise SystemExit(0)
''', {"exits": "igen_exit:Exits"})
    dev = tmp_path / "d.yaml"
    dev.write_text("concept: exits\nparams: {}\n")
    out = _igen(tmp_path, "devices", "show", str(dev))
    assert out.returncode == 1, (out.stdout, out.stderr)
    assert f"{dev}:2:" in out.stderr and "failed in build: SystemExit" in out.stderr
    assert "Traceback" not in out.stderr


def test_third_party_named_like_a_builtin_loses_and_is_reported_unless_selected(tmp_path):
    _install(tmp_path, "igen-extra", "igen_extra", GOOD + '''

class ExtraDgg(FakeDgg):
    name = "dgg"
''', {"dgg": "igen_extra:ExtraDgg"})
    out = _igen(tmp_path, "plugins", "--json")
    assert out.returncode == 0, out.stderr
    dggs = [e for e in json.loads(out.stdout) if e["name"] == "dgg"]
    assert len(dggs) == 2
    builtin = next(e for e in dggs if e["builtin"])
    extra = next(e for e in dggs if not e["builtin"])
    assert builtin["conflict"] is None and extra["loaded"]
    assert "built-in 'dgg' wins" in extra["conflict"] and "concept: igen-extra:dgg" in extra["conflict"]
    table = _igen(tmp_path, "plugins").stdout
    assert "CONFLICT" in table
    # the bare name is the built-in; the qualified name selects the plugin
    shipped = builtin_devices()["dgg"].read_text()
    assert "concept: dgg\n" in shipped
    plain = tmp_path / "plain.yaml"
    plain.write_text(shipped)
    chosen = tmp_path / "chosen.yaml"
    chosen.write_text(shipped.replace("concept: dgg\n", "concept: igen-extra:dgg\n"))
    code = ("import sys; from igen_cli.device import load_device; from igen_cli.registry import default_registry;"
            "r = default_registry();"
            "print(type(r.get('dgg')).__module__, type(r.get('igen-extra:dgg')).__module__)")
    env = {**os.environ, "PYTHONPATH": str(tmp_path) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    mods = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert mods.stdout.split() == ["igen_plugins.dgg", "igen_extra"], mods.stderr
    for f in (plain, chosen):
        out = _igen(tmp_path, "devices", "show", str(f), "--json")
        assert out.returncode == 0, out.stderr


class _Pendulum(Concept):
    name = "pendulum"
    description = "x"

    def build(self, params):
        return load_device("dgg").tree


class _BadDescription(_Pendulum):
    name = "baddesc"

    @property
    def description(self):
        raise SystemExit(3)


def test_registry_contains_base_exceptions_in_instantiation_and_attributes():
    def exits():
        raise SystemExit(0)
    reg = Registry([_entry("pendulum", "t", lambda: _Pendulum), _entry("gone", "t", exits),
                    _entry("baddesc", "t", lambda: _BadDescription)])
    assert set(reg.concepts) == {"pendulum"}
    errors = {e.name: e.error for e in reg.errors}
    assert errors["gone"].startswith("SystemExit") and errors["baddesc"].startswith("SystemExit")


def test_two_third_party_plugins_sharing_a_name_are_both_qualified_only(tmp_path):
    a = _entry("pendulum", "a", lambda: _Pendulum, dist="pkg-a")
    b = _entry("pendulum", "b", lambda: _Pendulum, dist="pkg-b")
    reg = Registry([a, b])
    assert "pendulum" not in reg.concepts and len(reg.conflicts) == 2
    assert reg.get("pkg-b:pendulum") is not None
    path = tmp_path / "p.yaml"
    path.write_text("concept: pendulum\nparams: {}\n")
    with pytest.raises(DeviceFileError, match=r"p.yaml:1:\d+: concept: .*ambiguous.*pkg-a:pendulum"):
        load_device(str(path), registry=reg)
