"""The bench's motor references: eq. (8) advanced one tick by RK4 (igen_cli.control.reference).

Checked against a plain transcription (the interpreted renderer and the washout's formula, RK4 by the
textbook), and for what it is for: along the prescribed motion alone (no bench) the undamped
nutation mode of a spinning device must not grow, where the former semi-implicit Euler step made it
grow at ~ w^2 h / 2 per second (issue 9)."""

import numpy as np
import pytest

from igen_cli.control.reference import advance_reference
from igen_cli.control.washout import Washout
from igen_cli.device import load_device
from igen_cli.model.fast import FastRenderer
from igen_cli.sim.motion import AxisSine
from _rk4 import textbook_rk4 as _textbook_rk4


def _renderer(name, ratio):
    dev = load_device(name)
    return dev, FastRenderer(dev.tree, ratio * np.asarray(dev.reference_inertia, float), threshold=None)


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_advance_reference_is_textbook_rk4_with_the_washout(name):
    dev, r = _renderer(name, 1.5)
    n = dev.tree.n_motors
    rng = np.random.default_rng(7)
    wo = Washout.build(dev.tree, {m: dict(order=2, cutoff_hz=0.3) for m in dev.tree.motors})
    ref = np.array([rng.normal(scale=0.3, size=n), rng.normal(scale=2.0, size=n)])
    om, dom, t, dt = rng.normal(size=3), rng.normal(size=3), 0.41, 1e-3
    expected, mean_acc = _textbook_rk4(r, wo, ref, om, dom, t, dt)
    got, out = ref.copy(), np.empty(2 * n + 4)
    advance_reference(r._ti, r._tf, got, om, dom, wo.gains, t, dt, r._buf, out)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out[:n], mean_acc, rtol=1e-12, atol=1e-12)
    # the tick's start, by the generic kernel the reference step runs (FastRenderer's default, the
    # kernel generated for the tree, agrees to rounding, not to the last bit the measure's min needs)
    generic = FastRenderer(dev.tree, r.inertia_a, threshold=None, specialise=False)
    q_ddot, tau_m, tau_des, measure = generic.render_one(ref[0], om, ref[1], dom)
    np.testing.assert_allclose(out[n:2 * n], tau_m, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out[2 * n:2 * n + 3], tau_des, rtol=1e-12, atol=1e-14)
    assert out[2 * n + 3] <= measure


def _nutation_growth(step, name, rpm, ratio, seconds=6.0, rate=1000.0):
    """Ratio of the gimbals' high-passed rate rms in the last second to the second one, integrating
    the references alone along eq. (9) with a 0.3 s fade-in (true Omega, no bench)."""
    from scipy.signal import butter, sosfiltfilt
    dev, r = _renderer(name, ratio)
    tree, n, dt = dev.tree, dev.tree.n_motors, 1.0 / rate
    wheel = np.array([m in tree.wheels for m in tree.motors])
    ref = np.array([np.zeros(n), np.where(wheel, rpm * np.pi / 30, 0.0)])
    motion, steps = AxisSine(), int(seconds * rate)
    rates = np.empty((steps, int((~wheel).sum())))
    for k in range(steps):
        t = k * dt
        s = min(t / 0.3, 1.0)
        w, dw = motion(float(t))
        fade, dfade = s * s * (3 - 2 * s), (6 * s - 6 * s * s) / 0.3 if t < 0.3 else 0.0
        step(r, ref, fade * w, fade * dw + dfade * w, dt)
        rates[k] = ref[1][~wheel]
        if not np.all(np.abs(ref[1][~wheel]) < 1e3):
            return np.inf
    hp = sosfiltfilt(butter(2, 2.0, "high", fs=rate, output="sos"), rates, axis=0)
    m = int(rate)
    return float(np.sqrt(np.mean(hp[-m:] ** 2)) / np.sqrt(np.mean(hp[m:2 * m] ** 2)))


def _rk4(r, ref, om, dom, dt):
    advance_reference(r._ti, r._tf, ref, om, dom, np.zeros((5, ref.shape[1])), 0.0, dt, r._buf,
                      np.empty(2 * ref.shape[1] + 4))


def _semi_implicit_euler(r, ref, om, dom, dt):
    ref[1] += np.asarray(r.render_one(ref[0], om, ref[1], dom)[0]) * dt
    ref[0] += ref[1] * dt


@pytest.mark.parametrize("name, rpm", [("prototype", 2000.0), ("dgg", 1000.0)])
def test_nutation_does_not_grow_under_rk4_where_semi_implicit_euler_diverges(name, rpm):
    assert _nutation_growth(_rk4, name, rpm, 1.5) < 1.3
    assert _nutation_growth(_semi_implicit_euler, name, rpm, 1.5) > 3.0   # the check can tell
