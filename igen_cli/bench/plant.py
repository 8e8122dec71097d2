"""The simulated bench's plant: full forward dynamics of the device held by a stiff hand, in numba.

State ``y = [quat (4, world <- frame, w first), Omega_B (3), q (n), q_dot (n), quat_ref (4)]``.
Forward dynamics ``M(q) Theta_ddot = [tau_a, tau_m] - b(q, Omega, q_dot)`` (the inverse of eq. 5-6),
solved by the public compiled kernel :attr:`igen_cli.model.fast.FastDynamics.kernel` (tested
against the numpy reference ``dynamics.forward_dynamics`` at 1e-12), with the motors' reflected rotor
and gearhead inertia ``J_rotor ratio^2`` on the diagonal of ``M22`` (the drive train the rendering
law does not model; the loop's feed-forward adds it back). ``Plant(..., compiled=False)`` runs the
same step through the numpy reference (``dynamics.mass_matrix`` and ``dynamics.bias``): slow, an
independent check for the tests.

The hand (the user) is a spring-damper on orientation and angular velocity toward the scenario
motion: ``tau_a = K e_R + D (Omega_ref - Omega)`` where ``e_R = 2 sign(w) vec(conj(quat) quat_ref)``
is the rotation error in frame coordinates and ``quat_ref`` integrates ``Omega_ref`` of the scenario.
``tau_a`` is the torque the user applies to the frame (eq. 5), i.e. what the handles' F/T sensors
measure.

Integration: classical RK4 with a fixed step (a multiple of the loop rate, 2 sub-steps by default).
Fixed step because the bench must cost the same every tick (an adaptive solver's step count is
unbounded in a stiff moment, which a real-time loop cannot afford) and because the motor torque is a
zero-order hold over each loop period anyway (the drive applies a constant current between two
commands), so there is nothing to gain from steps that straddle a period. RK4 rather than a
semi-implicit Euler step because the plant is undamped (gyroscopic, no friction): a first-order
step adds or removes energy at a rate that shows in the rendered torque, RK4's error at h = 0.5 ms
is far below the sensors' resolution (checked against scipy in the tests).
"""

from __future__ import annotations

import numpy as np

from ..model.jitcache import njit
from ..model import dynamics
from ..model.compiled.entries import forward_of
from ..model.compiled.entries import kernel as tree_kernel
from ..model.fast import FastDynamics

_JIT = dict(cache=True, error_model="numpy", nogil=True)
_JIT_NO_NRT = dict(_JIT, _nrt=False)
# the RK4 step allocates nothing: compiled without NRT reference counts (see model/compiled/kernels.py)


@njit(**_JIT_NO_NRT)
def _qmul(a, b, out):
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@njit(**_JIT_NO_NRT)
def _hand(y, n, wref, K, D, tau):
    """Hand torque on the frame (first 3 entries of ``tau``)."""
    qa = y[0:4]
    qr = y[7 + 2 * n:11 + 2 * n]
    # e = conj(qa) * qr
    w = qa[0] * qr[0] + qa[1] * qr[1] + qa[2] * qr[2] + qa[3] * qr[3]
    ex = qa[0] * qr[1] - qa[1] * qr[0] - qa[2] * qr[3] + qa[3] * qr[2]
    ey = qa[0] * qr[2] + qa[1] * qr[3] - qa[2] * qr[0] - qa[3] * qr[1]
    ez = qa[0] * qr[3] - qa[1] * qr[2] + qa[2] * qr[1] - qa[3] * qr[0]
    sg = 2.0 if w >= 0.0 else -2.0
    tau[0] = K * sg * ex + D * (wref[0] - y[4])
    tau[1] = K * sg * ey + D * (wref[1] - y[5])
    tau[2] = K * sg * ez + D * (wref[2] - y[6])


@njit(**_JIT_NO_NRT)
def _deriv(ti, tf, refl, fwd, buf, y, tau_m, wref, K, D, Q, W, QD, TAU, ACC, dy, tmp4, tmp4b):
    """``dy = dy/dt`` at ``y`` under the held ``tau_m`` and the hand toward ``wref``; ``fwd`` the
    tree's forward dynamics (``forward_rows`` or the one generated for the tree) as an address pair
    (:mod:`igen_cli.model.compiled.entries`)."""
    n = tau_m.shape[0]
    _hand(y, n, wref, K, D, TAU[0])
    for i in range(n):
        TAU[0, 3 + i] = tau_m[i]
        Q[0, i] = y[7 + i]
        QD[0, i] = y[7 + n + i]
    for a in range(3):
        W[0, a] = y[4 + a]
    forward_of(fwd[0], fwd[1])(ti, tf, refl, Q, W, QD, TAU, buf, ACC)
    # quat_dot = 0.5 quat * (0, Omega)
    tmp4[0] = 0.0
    tmp4[1] = y[4]
    tmp4[2] = y[5]
    tmp4[3] = y[6]
    _qmul(y[0:4], tmp4, tmp4b)
    for k in range(4):
        dy[k] = 0.5 * tmp4b[k]
    for k in range(3):
        dy[4 + k] = ACC[0, k]
    for i in range(n):
        dy[7 + i] = y[7 + n + i]
        dy[7 + n + i] = ACC[0, 3 + i]
    o = 7 + 2 * n
    tmp4[1] = wref[0]
    tmp4[2] = wref[1]
    tmp4[3] = wref[2]
    _qmul(y[o:o + 4], tmp4, tmp4b)
    for k in range(4):
        dy[o + k] = 0.5 * tmp4b[k]


def rk4_work_size(n):
    """Floats of scratch :func:`_rk4` needs for ``n`` motors (see :meth:`Plant.step`)."""
    L, N = 11 + 2 * n, n + 3
    return 2 * n + 3 + 2 * N + 5 * L + 8


@njit(**_JIT_NO_NRT)
def _rk4(ti, tf, refl, fwd, buf, y, tau_m, wrefs, K, D, h, tau_out, work):
    """One RK4 step of ``y`` in place; ``wrefs (3, 3)``: Omega_ref at t, t + h/2, t + h; ``fwd`` the
    tree's forward dynamics as an address pair (:attr:`Plant.forward`).
    ``tau_out`` receives the hand torque at the end of the step. ``work``: scratch of
    :func:`rk4_work_size` floats, carved into the stages' arrays (no allocation per step: the
    compiled bench loop calls this every tick; one-row views by ``x[None, :]``: a reshape
    calls a C helper)."""
    L = y.shape[0]
    n = tau_m.shape[0]
    N = n + 3
    o = 0
    Q = work[o:o + n][None, :]
    o += n
    W = work[o:o + 3][None, :]
    o += 3
    QD = work[o:o + n][None, :]
    o += n
    TAU = work[o:o + N][None, :]
    o += N
    ACC = work[o:o + N][None, :]
    o += N
    k1 = work[o:o + L]
    o += L
    k2 = work[o:o + L]
    o += L
    k3 = work[o:o + L]
    o += L
    k4 = work[o:o + L]
    o += L
    yt = work[o:o + L]
    o += L
    t4 = work[o:o + 4]
    t4b = work[o + 4:o + 8]
    _deriv(ti, tf, refl, fwd, buf, y, tau_m, wrefs[0], K, D, Q, W, QD, TAU, ACC, k1, t4, t4b)
    for i in range(L):
        yt[i] = y[i] + 0.5 * h * k1[i]
    _deriv(ti, tf, refl, fwd, buf, yt, tau_m, wrefs[1], K, D, Q, W, QD, TAU, ACC, k2, t4, t4b)
    for i in range(L):
        yt[i] = y[i] + 0.5 * h * k2[i]
    _deriv(ti, tf, refl, fwd, buf, yt, tau_m, wrefs[1], K, D, Q, W, QD, TAU, ACC, k3, t4, t4b)
    for i in range(L):
        yt[i] = y[i] + h * k3[i]
    _deriv(ti, tf, refl, fwd, buf, yt, tau_m, wrefs[2], K, D, Q, W, QD, TAU, ACC, k4, t4, t4b)
    for i in range(L):
        y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    # renormalise both quaternions
    o = 7 + 2 * n
    for base in (0, o):
        s = np.sqrt(y[base] ** 2 + y[base + 1] ** 2 + y[base + 2] ** 2 + y[base + 3] ** 2)
        for k in range(4):
            y[base + k] /= s
    _hand(y, n, wrefs[2], K, D, tau_out)


class Plant:
    """The device held by a stiff hand; :meth:`step` advances by ``h`` under held motor torques.

    ``compiled=False``: the same RK4 step through the numpy reference dynamics (slow; for tests)."""

    def __init__(self, tree, reflected_inertia, hand_stiffness, hand_damping, q0, qd0, compiled=True):
        self.tree = tree
        self.n = n = tree.n_motors
        self._refl = np.ascontiguousarray(reflected_inertia, dtype=np.float64)
        self.dynamics = FastDynamics(tree, motor_inertia=self._refl)
        self._kargs = self.dynamics.kernel.args
        self._buf = self.dynamics.scratch()
        self.K, self.D = float(hand_stiffness), float(hand_damping)
        self.y = np.zeros(11 + 2 * n)
        self.y[0] = 1.0
        self.y[7 + 2 * n] = 1.0
        self.y[7:7 + n] = q0
        self.y[7 + n:7 + 2 * n] = qd0
        self.tau_hand = np.zeros(3)
        self.work = np.zeros(rk4_work_size(n))
        self.t = 0.0
        self.compiled = bool(compiled)
        self.forward = None
        """The tree's forward dynamics for :func:`_rk4` as an address pair: the kernel generated for
        the tree's structure where there is one (:mod:`igen_cli.model.compiled.entries`)."""
        if self.compiled:       # load the kernel now (not in the loop's first tick): a step on a copy
            ti, tf, refl = self._kargs
            self.forward = tree_kernel("forward", ti, tf, n)
            _rk4(ti, tf, refl, self.forward, self._buf, self.y.copy(), np.zeros(n), np.zeros((3, 3)), self.K, self.D, 1e-3,
                 np.zeros(3), self.work)

    def __getstate__(self):
        """Pickled (or copied to another process) without :attr:`forward`: kernel addresses are this
        process's; the copy resolves its own."""
        state = dict(self.__dict__)
        state["forward"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        if self.compiled:
            ti, tf, _ = self._kargs
            self.forward = tree_kernel("forward", ti, tf, self.n)

    @property
    def omega(self):
        return self.y[4:7]

    @property
    def q(self):
        return self.y[7:7 + self.n]

    @property
    def q_dot(self):
        return self.y[7 + self.n:7 + 2 * self.n]

    def accel(self, tau_a, tau_m):
        """``Theta_ddot`` at the current state for given torques (for tests against the reference)."""
        if not self.compiled:
            return self._accel_py(self.y, np.concatenate([tau_a, tau_m]))
        return np.concatenate(self.dynamics.forward_one(self.q, self.omega, self.q_dot, tau_a, tau_m))

    def step(self, tau_m, wrefs, h):
        """One RK4 step of length ``h`` with motor torques ``tau_m`` held; ``wrefs (3, 3)`` the
        hand's Omega_ref at t, t + h/2 and t + h."""
        if not self.compiled:
            return self._step_py(np.asarray(tau_m, float), np.asarray(wrefs, float), float(h))
        ti, tf, refl = self._kargs
        _rk4(ti, tf, refl, self.forward, self._buf, self.y, np.ascontiguousarray(tau_m, dtype=np.float64),
             np.ascontiguousarray(wrefs, dtype=np.float64), self.K, self.D, float(h), self.tau_hand, self.work)
        self.t += h

    # -- the numpy reference (compiled=False) ----------------------------------------------------
    def _accel_py(self, y, tau):
        n = self.n
        q, om, qd = y[7:7 + n], y[4:7], y[7 + n:7 + 2 * n]
        M = dynamics.mass_matrix(self.tree, q)
        M[3:, 3:] += np.diag(self._refl)
        return np.linalg.solve(M, tau - dynamics.bias(self.tree, q, om, qd))

    def _hand_py(self, y, wref):
        n = self.n
        qa, qr = y[0:4], y[7 + 2 * n:11 + 2 * n]
        w = qa @ qr
        e = qa[0] * qr[1:] - qr[0] * qa[1:] - np.cross(qa[1:], qr[1:])
        return self.K * (2.0 if w >= 0 else -2.0) * e + self.D * (wref - y[4:7])

    def _deriv_py(self, y, tau_m, wref):
        n = self.n
        acc = self._accel_py(y, np.concatenate([self._hand_py(y, wref), tau_m]))
        dy = np.empty_like(y)
        dy[0:4] = 0.5 * _qmul_py(y[0:4], np.r_[0.0, y[4:7]])
        dy[4:7] = acc[:3]
        dy[7:7 + n] = y[7 + n:7 + 2 * n]
        dy[7 + n:7 + 2 * n] = acc[3:]
        o = 7 + 2 * n
        dy[o:o + 4] = 0.5 * _qmul_py(y[o:o + 4], np.r_[0.0, wref])
        return dy

    def _step_py(self, tau_m, wrefs, h):
        y = self.y
        k1 = self._deriv_py(y, tau_m, wrefs[0])
        k2 = self._deriv_py(y + 0.5 * h * k1, tau_m, wrefs[1])
        k3 = self._deriv_py(y + 0.5 * h * k2, tau_m, wrefs[1])
        k4 = self._deriv_py(y + h * k3, tau_m, wrefs[2])
        y += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        o = 7 + 2 * self.n
        y[0:4] /= np.linalg.norm(y[0:4])
        y[o:o + 4] /= np.linalg.norm(y[o:o + 4])
        self.tau_hand[:] = self._hand_py(y, wrefs[2])
        self.t += h


def _qmul_py(a, b):
    return np.array([a[0] * b[0] - a[1:] @ b[1:], *(a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:]))])
