"""Inputs the compiled-kernel tests share (test_fast_kernel, test_specialise, test_bench_kernels):
an anisotropic rendered inertia, the three steering modes, random states far from trivial."""

import numpy as np

from igen_cli.model.compiled import kernels

IA = np.array([[6.0e-3, 0.3e-3, -0.2e-3], [0.3e-3, 5.0e-3, 0.1e-3], [-0.2e-3, 0.1e-3, 7.0e-3]])
"""A rendered inertia with off-diagonal terms (kg m^2)."""
STEERING = {"exact": {}, "robust": dict(sr_threshold=0.3, sr_damping=0.1),
            "null-space": dict(ns_gain=0.5, ns_damping=0.2)}
"""The renderer's steering modes, by name: its keyword arguments."""
JIT = hasattr(kernels._packed_rows, "signatures")      # False under NUMBA_DISABLE_JIT


def states(n, B, seed=5):
    """``Q, Omega, Q_dot, Omega_dot, Q_ddot`` of ``B`` random states of ``n`` motors: gimbals within
    +-1.2 rad, some wheels at 300 rad/s (drawn in that order, so the first four do not depend on
    whether the fifth is used)."""
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-1.2, 1.2, (B, n))
    QD = rng.normal(0.0, 20.0, (B, n)) + rng.choice([0.0, 300.0], (B, n))
    return Q, rng.normal(0.0, 3.0, (B, 3)), QD, rng.normal(0.0, 10.0, (B, 3)), rng.normal(0.0, 50.0, (B, n))
