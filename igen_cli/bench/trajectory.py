"""Gimbal reference trajectories of the bench's ``trajectory`` mode (the video's model check).

:class:`SineTrajectory` is the video's: each gimbal follows ``q = s(t) A sin(w t)``, faded in over
``fade_s`` by a smoothstep ``s`` so the drives do not start with a velocity step, with its exact
derivatives. The arithmetic is one compiled kernel (:func:`sine_trajectory`) that the Python
controller (:meth:`SineTrajectory.__call__`) and the compiled virtual-clock loop
(:mod:`igen_cli.bench.fastloop`) both call: one definition, the same numbers in both loops.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.jitcache import njit
from ..sim.motion import smoothstep_jit

_JIT = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def sine_trajectory(t, amp, freq, fade_s, q, qd, qdd):
    """``q, q_dot, q_ddot`` (in place, one entry per gimbal) of ``s(t) A sin(2 pi f t)`` with the
    smoothstep fade-in (:func:`igen_cli.sim.motion.smoothstep`) of ``u = clip(t / fade_s, 0, 1)``."""
    u = min(max(t / fade_s, 0.0), 1.0)
    s, ds, dds = smoothstep_jit(u)
    ds = ds / fade_s if u < 1 else 0.0
    dds = dds / fade_s ** 2 if u < 1 else 0.0
    for k in range(amp.shape[0]):
        a = amp[k]
        w = 2 * math.pi * freq[k]
        x, dx, ddx = a * math.sin(w * t), a * w * math.cos(w * t), -a * w * w * math.sin(w * t)
        q[k] = s * x
        qd[k] = ds * x + s * dx
        qdd[k] = dds * x + 2 * ds * dx + s * ddx


class SineTrajectory:
    """``trajectory(t) -> (q, q_dot, q_ddot)`` of the gimbal motors (outer gimbal first):
    ``gimbals`` = ``((amplitude_rad, frequency_hz), ...)``, faded in over ``fade_s``."""

    def __init__(self, gimbals, fade_s):
        self.amp = np.array([a for a, _ in gimbals], dtype=float)
        self.freq = np.array([f for _, f in gimbals], dtype=float)
        self.fade_s = float(fade_s)

    def __call__(self, t):
        m = self.amp.size
        q, qd, qdd = np.empty(m), np.empty(m), np.empty(m)
        sine_trajectory(float(t), self.amp, self.freq, self.fade_s, q, qd, qdd)
        return q, qd, qdd
