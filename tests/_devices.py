"""Built-in device files as tests start from them."""

from __future__ import annotations

import re

from igen_cli.bench.backends import bench_config
from igen_cli.device import load_device


def untuned_text(name: str) -> str:
    """The built-in device ``name``'s file text without the ``tuning:`` section it ships (igen tune's
    design), for tests that append their own ``tuning:`` or want the untuned loop."""
    text = open(load_device(name).path).read()
    return re.sub(r"(?ms)^tuning:.*?(?=^[^\s#]|\Z)", "", text).rstrip("\n") + "\n"


def untuned_device(tmp_path, name: str, extra: str = ""):
    """``name`` written to ``tmp_path`` without its tuning (plus ``extra`` YAML text), loaded."""
    p = tmp_path / f"{name}-untuned.yaml"
    p.write_text(untuned_text(name) + ("\n" + extra if extra else ""))
    return load_device(str(p))


def short_config(device):
    """The simulated bench's config for ``device`` with 0.1 s of calibration and of spin-up (a
    ramp the built-in devices' wheel motors can drive at the default 500 rpm): quick sessions."""
    cfg = bench_config(device, "sim")
    cfg["calibration_s"], cfg["spinup_s"] = 0.1, 0.1
    return cfg
