"""igen's kernels in numba's on-disk cache are keyed on every kernel source, not only their own
file (igen_cli/model/jitcache.py): a cached kernel that compiled a callee from another file into
itself is recompiled when that callee changes."""

import os
import subprocess
import sys
import textwrap

from igen_cli.model import jitcache

CALLER = """
from numba import njit
from .callee import g


@njit(cache=True)
def f():
    return g()
"""


def _package(tmp_path, value):
    pkg = tmp_path / "pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "caller.py").write_text(CALLER)
    callee = pkg / "callee.py"
    callee.write_text(f"from numba import njit\n\n\n@njit(cache=True)\ndef g():\n    return {value}\n")
    st = os.stat(callee)
    os.utime(callee, (st.st_atime + value, st.st_mtime + value))     # a later stamp, however fast the edit
    return pkg


def _run(tmp_path, keyed):
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        if {keyed!r}:
            from igen_cli.model import jitcache
            jitcache.install_locator({str(tmp_path / 'pkg')!r})
        from pkg.caller import f
        print(f(), f._cache._impl._locator.__class__.__name__)
    """)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.split()


def test_a_callee_edited_in_another_file_recompiles_its_cached_caller(tmp_path):
    _package(tmp_path, 1)
    assert _run(tmp_path, True) == ["1", "IgenInTreeCacheLocator"]         # compiled, cached
    assert _run(tmp_path, True)[0] == "1"                                  # loaded from the cache
    _package(tmp_path, 2)                                                  # only the callee's file changes
    assert _run(tmp_path, True)[0] == "2"


def test_igens_kernels_use_the_keyed_locator_and_the_digest_follows_every_source(tmp_path):
    from igen_cli.bench import fastloop
    from igen_cli.control import orbit_hold
    from igen_cli.model.compiled import kernels
    from igen_cli.sim import compiled_ode
    for d in (kernels._packed_rows, fastloop._run_block, orbit_hold.orbit_hold_step, compiled_ode.run):
        assert type(d._cache._impl._locator).__name__.startswith("Igen"), d
    loc = kernels._packed_rows._cache._impl._locator
    assert loc.get_source_stamp()[1] == jitcache.sources_digest(jitcache.PACKAGE_DIR)
    (tmp_path / "a.py").write_text("from numba import njit\n")
    (tmp_path / "notes.py").write_text("x = 1\n")
    d0 = jitcache.sources_digest(str(tmp_path))
    jitcache._digests.clear()
    (tmp_path / "notes.py").write_text("x = 2\n")               # a constant a kernel may have frozen in
    d1 = jitcache.sources_digest(str(tmp_path))
    assert d1 != d0
    jitcache._digests.clear()
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "gen.py").write_text("y = 1\n")  # caches are not sources
    assert jitcache.sources_digest(str(tmp_path)) == d1
    jitcache._digests.clear()
