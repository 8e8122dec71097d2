"""The documentation site: generated reference pages up to date, the example plugin package works."""

import importlib
import pathlib
import subprocess
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "igen-pyramid"


def test_generated_reference_pages_are_current():
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_docs.py"), "--check"],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr


def test_generated_files_page_lists_every_bench_key():
    from igen_cli.config.bench import BENCH_SCHEMA
    text = (ROOT / "docs" / "reference" / "files.md").read_text()
    for key in BENCH_SCHEMA.fields:
        assert f"`bench.{key}`" in text


@pytest.fixture()
def pyramid(monkeypatch):
    """The example plugin's class, imported from its source tree (nothing installed)."""
    monkeypatch.syspath_prepend(str(EXAMPLE / "src"))
    sys.modules.pop("igen_pyramid", None)
    yield importlib.import_module("igen_pyramid").PyramidWheels
    sys.modules.pop("igen_pyramid", None)


def test_example_plugin_loads_through_the_registry(pyramid):
    from igen_cli.device import load_device
    from igen_cli.model import rendering
    from igen_cli.registry import Registry
    from igen_cli.sim.scenario import Scenario
    from igen_cli.sim.simulate import simulate

    dev = load_device(str(EXAMPLE / "devices" / "pyramid.yaml"), registry=Registry.from_classes(pyramid))
    assert dev.concept == "pyramid" and dev.motors == ("wheel_a", "wheel_b", "wheel_c")
    assert dev.tree.total_mass == pytest.approx(0.7)
    # the wheels sit on the +Z side: the centre of mass moves up Z and X, Y lose m |c|^2 (section IV-B)
    I = np.diag(dev.reference_inertia)
    assert I[0] == pytest.approx(I[1], rel=1e-9) and I[2] > I[0]
    assert rendering.singularity_measure(dev.tree, np.zeros(3)) > rendering.DEFAULT_SINGULARITY_THRESHOLD
    r = simulate(dev, Scenario().with_(duration_s=0.2))
    assert r.status == "ok"


def test_example_plugin_orthogonal_axes_at_the_centre_are_isotropic(pyramid, tmp_path):
    from igen_cli.device import load_device
    from igen_cli.registry import Registry

    path = tmp_path / "centred.yaml"
    path.write_text((EXAMPLE / "devices" / "pyramid.yaml").read_text().replace("offset_m: 0.05", "offset_m: 0.0"))
    dev = load_device(str(path), registry=Registry.from_classes(pyramid))
    # frame 1.5e-3 + per axis 2 x transverse + axial (the axes are orthonormal)
    np.testing.assert_allclose(dev.reference_inertia, (1.5e-3 + 2 * 1.5e-4 + 2.9e-4) * np.eye(3), atol=1e-9)


def test_example_plugin_refuses_parallel_axes_with_a_located_error(pyramid, tmp_path):
    from igen_cli.device import load_device
    from igen_cli.errors import IgenError
    from igen_cli.registry import Registry

    path = tmp_path / "flat.yaml"
    path.write_text((EXAMPLE / "devices" / "pyramid.yaml").read_text().replace("tilt_deg: 54.7356", "tilt_deg: 0"))
    with pytest.raises(IgenError, match="tilt_deg"):
        load_device(str(path), registry=Registry.from_classes(pyramid))


def test_example_plugin_declares_its_entry_point(pyramid):
    tomllib = pytest.importorskip("tomllib")
    meta = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())
    eps = meta["project"]["entry-points"]["igen.concepts"]
    assert list(eps) == [pyramid.name]
    module, attr = eps[pyramid.name].split(":")
    assert getattr(importlib.import_module(module), attr) is pyramid


def test_readme_links_resolve():
    import re
    text = (ROOT / "README.md").read_text()
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if not target.startswith(("http://", "https://")):
            assert (ROOT / target).exists(), target
