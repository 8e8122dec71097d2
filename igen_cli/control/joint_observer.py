"""The motors' positions as the PIDs see them: an encoder observer over each motor's own dynamics
(issue 9).

Why: a direct-drive flywheel's encoder (2048 counts per revolution: 3.07 mrad) moves 17-34 counts per
1 kHz tick at 500-1000 rpm, so its quantization error is white at +-1/2 count. Through the PID's
derivative term (``kd = 2 zeta J w``, filtered at 100 Hz) that is ~20 mN m rms of torque noise per
wheel, white to 500 Hz; its reaction on the frame is what the hand felt above 20 Hz on the simulated
bench (94 % of the felt error for the DGG at 1000 rpm, 95 % for the flywheel concept at 500 rpm,
measured by removing each source in turn). A gimbal behind its 29:1 gearhead sees 29 times finer
counts and is not affected.

What: per observed motor a two-state predictor-corrector (position, speed),

    q- = q + dt v + dt^2 / 2 a,   v- = v + dt a,   r = q_enc - q-,   q = q- + l1 r,   v = v- + l2 r,

with the acceleration predicted from the model, ``a = q_ddot_ref + (tau - tau_ff) / J_free`` (the
reference's own acceleration plus what the PID added beyond the feed-forward, over the joint's free
inertia ``(M^-1)_jj`` at home with the drive's reflected inertia), and ``l1 = 1 - p^2``,
``l2 = (1 - p)^2 / dt`` placing both poles of the estimation error at ``p = exp(-2 pi f_c dt)``. The
cut-off ``f_c`` trades quantization noise (passed ~ f_c^1.5) against what the model does not know
(friction, torque-constant error: tracked within ~1 / f_c^2); 4 Hz removes the noise and, with the
drives' torque 15 % off, still costs nothing in band. Only the wheels by default: a gimbal's free
inertia changes as the gimbals turn (the DGG), and its counts are fine already.

The observer runs inside the bench's per-tick kernel (:func:`igen_cli.bench.controller._feedback`),
which calls :func:`observe` before the PIDs and :func:`predict_input` after the torque is known.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = dict(cache=True, error_model="numpy", nogil=True)

ROWS = 5
"""Rows of the observer's state array: ``q_hat, v_hat, a_pred, active (1/0), 1 / J_free``."""


def gains(cutoff_hz: float, dt: float) -> np.ndarray:
    """``[l1, l2]``: both poles of the estimation error at ``exp(-2 pi cutoff_hz dt)`` (see module)."""
    p = math.exp(-2 * math.pi * cutoff_hz * dt)
    return np.array([1.0 - p * p, (1.0 - p) ** 2 / dt])


def state(active, inverse_inertia) -> np.ndarray:
    """A fresh ``(ROWS, n)`` state for the motors where ``active`` is true."""
    active = np.asarray(active, bool)
    out = np.zeros((ROWS, active.size))
    out[3] = active
    out[4] = inverse_inertia
    return out


def free_inverse_inertia(mass_matrix_home, reflected_inertia) -> np.ndarray:
    """``1 / J_free`` per motor: the diagonal of ``M^-1`` at home, the drives' reflected inertia added
    to the motor rows (eq. 2's M; the frame free, as it is to the hand above the hand's ~15 Hz)."""
    M = np.array(mass_matrix_home, float)
    n = M.shape[0] - 3
    M[3:, 3:] += np.diag(np.asarray(reflected_inertia, float) * np.ones(n))
    return np.diag(np.linalg.inv(M))[3:].copy()


def noise_response(cutoff_hz: float, dt: float, f_hz) -> np.ndarray:
    """``E(e^{j w dt}) / N``: the estimate's error per unit of encoder error (quantization) at ``f_hz``.

    With the model exact the estimation error obeys ``x_k = A x_{k-1} + b n_k`` whatever the input
    (``x = [q_hat - q, v_hat - v]``, ``A = [[1 - l1, (1 - l1) dt], [-l2, 1 - l2 dt]]``,
    ``b = [l1, l2]``): a low-pass at ``cutoff_hz`` on the counts' error, which is all the PIDs of
    observed motors see of it (:func:`igen_cli.control.loop_design.encoder_noise_torque`)."""
    l1, l2 = gains(cutoff_hz, dt)
    A = np.array([[1.0 - l1, (1.0 - l1) * dt], [-l2, 1.0 - l2 * dt]])
    b = np.array([l1, l2])
    zi = np.exp(-2j * np.pi * np.asarray(f_hz, float) * dt)          # z^-1
    # e_q = [1, 0] (I - A z^-1)^-1 b, the 2 x 2 inverse written out
    a11, a12, a21, a22 = 1 - A[0, 0] * zi, -A[0, 1] * zi, -A[1, 0] * zi, 1 - A[1, 1] * zi
    return (a22 * b[0] - a12 * b[1]) / (a11 * a22 - a12 * a21)


@njit(**_JIT)
def observe(obs, gain, pos, vel, dt, first, pos_out, vel_out):
    """One tick of the observer (module docstring) in place on ``obs (ROWS, n)``; ``pos_out``,
    ``vel_out`` get the estimates where a motor is observed and the readings elsewhere. The first
    call starts each estimate at the reading."""
    l1, l2 = gain[0], gain[1]
    for k in range(pos.shape[0]):
        if obs[3, k] == 0.0:
            pos_out[k], vel_out[k] = pos[k], vel[k]
            continue
        if first:
            obs[0, k], obs[1, k] = pos[k], vel[k]
        else:
            a = obs[2, k]
            qp = obs[0, k] + dt * obs[1, k] + 0.5 * dt * dt * a
            vp = obs[1, k] + dt * a
            r = pos[k] - qp
            obs[0, k] = qp + l1 * r
            obs[1, k] = vp + l2 * r
        pos_out[k], vel_out[k] = obs[0, k], obs[1, k]


@njit(**_JIT)
def predict_input(obs, q_ddot_ref, tau_ff, tau):
    """The acceleration the observer predicts for the next tick: ``q_ddot_ref + (tau - tau_ff) / J_free``."""
    for k in range(q_ddot_ref.shape[0]):
        obs[2, k] = q_ddot_ref[k] + obs[4, k] * (tau[k] - tau_ff[k])
