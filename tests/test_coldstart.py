"""No silent first run (issue 14, part 2): the one-time compile message and lazy command imports."""

import os
import subprocess
import sys

import numpy as np
import pytest

from igen_cli.commands import main
from igen_cli.model import jitcache
from igen_cli.model.compiled.renderer import _RENDER_KERNELS
from igen_cli.model.fast import FastRenderer
from igen_cli.device import load_device

RENDER = _RENDER_KERNELS


def test_loaded_kernels_need_no_compile():
    fr = FastRenderer(load_device("dgg").tree, np.eye(3) * 5e-3, threshold=None).warmup()
    assert fr.specialised is not None                   # the DGG renders through its generated kernel
    assert not jitcache.needs_compile(fr.kernels())
    assert set(fr.kernels()) >= set(fr.specialised.dispatchers)


def test_the_tree_kernel_says_it_compiles_and_is_cached_on_disk(tmp_path):
    """The kernel generated for a tree structure (``compiled.specialise``) is its own group of the
    notice ("tree"): with an empty numba cache it needs compiling; once one process has used it,
    the next loads it (the generated source and numba's index under ``NUMBA_CACHE_DIR``)."""
    assert "tree" in jitcache.COMPILE_ESTIMATE_S and "tree" in main.GROUP_NAMES
    code = ("import sys, numpy as np; from igen_cli.model import jitcache; "
            "from igen_cli.device import load_device; from igen_cli.model.fast import FastRenderer; "
            "fr = FastRenderer(load_device('flywheels').tree, np.eye(3) * 5e-3, threshold=None); "
            "z = np.zeros((2, 3)); fr._resolve(); print(jitcache.needs_compile((fr.specialised.rows,))); "
            "fr.render_batch(z, z, z, z); print(fr.specialised.path)")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert first.stdout.split()[0] == "True" and second.stdout.split()[0] == "False"
    path = first.stdout.split()[1]
    assert path == second.stdout.split()[1] and path.startswith(str(tmp_path / "cache"))


def test_an_empty_cache_needs_compile(tmp_path):
    """A fresh process with an empty numba cache directory: the index is missing, so numba will
    compile (checked without compiling: cheap)."""
    code = ("from igen_cli.model import jitcache; from igen_cli.model.compiled import kernels as k; "
            "print(jitcache.needs_compile((k._render_one, k._render_rows)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path)))
    assert out.stdout.strip() == "True"


def test_a_call_whose_signature_is_not_cached_needs_compile(tmp_path):
    """The question asked of one call: a dispatcher with one signature cached on disk (the
    integrator's generic version) still compiles another (the DGG's sized one). In a second process
    the cached signature needs no compile and the other does; in the first, the one just compiled
    needs none (a tiny cached kernel in its own module: cheap)."""
    (tmp_path / "tiny.py").write_text("from numba import njit\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import tiny; from igen_cli.model import jitcache as j; "
            "before = j.needs_compile((tiny.twice,), (1,)); tiny.twice(1) if sys.argv[2] == 'call' else None; "
            "print(before, j.needs_compile((tiny.twice,), (1,)), j.needs_compile((tiny.twice,), (1.5,)), "
            "j.needs_compile((tiny.twice,)))")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    run = lambda what: subprocess.run([sys.executable, "-c", code, str(tmp_path), what], capture_output=True,  # noqa: E731
                                      text=True, check=True, env=env).stdout.split()
    assert run("call") == ["True", "False", "True", "False"]       # compiled here: int cached, float not
    assert run("ask") == ["False", "False", "True", "False"]        # a new process: int on disk, float not


@pytest.fixture
def fresh(monkeypatch):
    monkeypatch.setattr(jitcache, "_announced", set())
    monkeypatch.setattr(jitcache, "_reporter", main._compile_notice)   # what the CLI installs
    monkeypatch.delenv("IGEN_QUIET_COMPILE", raising=False)


def test_the_cli_installs_the_message():
    assert jitcache._reporter is main._compile_notice


def test_no_reporter_no_message(monkeypatch, capsys):
    monkeypatch.setattr(jitcache, "_announced", set())
    monkeypatch.setattr(jitcache, "_reporter", None)
    monkeypatch.setattr(jitcache, "needs_compile", lambda d, args=None: True)
    with jitcache.compiling(RENDER, "render"):
        pass
    assert capsys.readouterr().err == ""


def test_message_once_on_stderr_when_compiling(fresh, monkeypatch, capsys):
    monkeypatch.setattr(jitcache, "needs_compile", lambda d, args=None: True)
    for _ in range(3):
        with jitcache.compiling(RENDER, "render"):
            pass
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.count("compiling igen's rendering-law kernels, once: ~5 s") == 1
    assert "done in" in out.err


def test_a_group_compiled_inside_another_says_so_on_a_line_of_its_own(fresh, monkeypatch, capsys):
    """The bench's tree kernels compile inside the bench loop's notice (the plant is built in the
    bench's warm-ups): the inner notice on its own indented line, each "done" after its own."""
    monkeypatch.setattr(jitcache, "needs_compile", lambda d, args=None: True)
    with jitcache.compiling(RENDER, "bench"):
        with jitcache.compiling(RENDER, "bench-tree"):
            pass
    err = capsys.readouterr().err
    lines = err.split("\n")
    assert lines[0].startswith("compiling igen's bench-loop kernels") and lines[0].endswith("...")
    assert lines[1].startswith("  compiling igen's device-specialised bench kernels") and "done in" in lines[1]
    assert lines[2].startswith("  bench-loop kernels done in") and lines[3] == "" and len(lines) == 4


def test_no_message_when_cached_or_quiet(fresh, monkeypatch, capsys):
    fr = FastRenderer(load_device("dgg").tree, np.eye(3) * 5e-3)
    with monkeypatch.context() as m:        # compiled (a cold cache) or loaded, silently, first
        m.setattr(jitcache, "_reporter", None)
        fr.warmup()
    with jitcache.compiling(fr.kernels(), "render"):      # loaded: nothing to compile, nothing said
        fr.warmup()
    monkeypatch.setattr(jitcache, "needs_compile", lambda d, args=None: True)
    monkeypatch.setenv("IGEN_QUIET_COMPILE", "1")
    with jitcache.compiling(RENDER, "forward"):
        pass
    assert capsys.readouterr().err == ""


def test_simulate_does_not_import_other_commands():
    code = ("import sys; from igen_cli.commands.main import cli; "
            "cli.get_command(None, 'simulate'); "
            "print(sorted(m for m in sys.modules if m.startswith('igen_cli.commands.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "igen_cli.commands.simulate" in out.stdout
    for other in ("tune", "run", "validate", "sweep"):
        assert f"igen_cli.commands.{other}'" not in out.stdout


def test_help_lists_every_command():
    from click.testing import CliRunner
    from igen_cli.commands.main import LAZY_COMMANDS, cli
    res = CliRunner().invoke(cli, ["--help"])
    assert res.exit_code == 0
    for name in LAZY_COMMANDS:
        assert name in res.output


def test_a_bench_run_says_when_its_kernels_compile(tmp_path):
    """The bench's kernels (simulated bench, controller, compiled tick and loop) are the notice's
    "bench" group: with an empty numba cache they need compiling (a cold ``igen run`` sat ~30 s
    silent before), once a run has loaded them they do not."""
    from igen_cli.bench.session import _bench_kernels, run_session
    from igen_cli.sim.scenario import Scenario
    code = ("from igen_cli.model import jitcache; from igen_cli.bench.session import _bench_kernels; "
            "print(jitcache.needs_compile(_bench_kernels()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache")))
    assert out.stdout.strip() == "True"
    assert "bench" in jitcache.COMPILE_ESTIMATE_S
    run_session(load_device("dgg"), Scenario().with_(duration_s=0.2), tmp_path / "run", csv=False)
    assert not jitcache.needs_compile(_bench_kernels())


def test_compile_time_is_counted_once_and_kept_out_of_the_stages(fresh, monkeypatch, capsys):
    """A first run's compiling (announced by ``compiling``) is ``timing.compile_s``, not the washout
    design's or the evaluation's time (the design of a first run said 24.5 s, 0.4 s of it designing);
    a group compiled inside another is counted once."""
    import time
    from types import SimpleNamespace

    from igen_cli.commands.simulate import _timing
    monkeypatch.setattr(jitcache, "needs_compile", lambda d, args=None: True)
    monkeypatch.setattr(main, "_COMPILES", [])
    start = time.perf_counter()
    with jitcache.compiling(RENDER, "bench"):
        with jitcache.compiling(RENDER, "bench-tree"):
            time.sleep(0.2)
    designed = time.perf_counter()
    time.sleep(0.05)
    simulated = time.perf_counter()
    assert 0.2 <= main.compile_seconds(start, designed) <= designed - start
    assert main.compile_seconds(designed, simulated) == 0.0
    result = SimpleNamespace(stats={"compute_s": 0.01}, replay=None, t=np.linspace(0.0, 1.0, 11))
    tm = _timing(result, start, designed, simulated, True, None)
    assert tm["compile_s"] == main.compile_seconds(start, designed)
    assert tm["washout_design_s"] == pytest.approx(designed - start - tm["compile_s"], abs=1e-9)
    assert tm["washout_design_s"] < 0.2 and tm["evaluate_s"] == pytest.approx(simulated - designed - 0.01, abs=1e-9)
    capsys.readouterr()
