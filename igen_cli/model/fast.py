"""Compiled kernel of the rendering law (paper, eq. 5-8) over the generic rigid-body tree.

Why it exists: the numpy path (``dynamics.py`` / ``rendering.py``) is batched and readable but pays
numpy's per-call overhead on tiny arrays, so one state costs several hundred microseconds, far too
slow for a 1 kHz control loop or a simulation that re-evaluates the law every step. This module
runs the *same* math in one numba kernel per entry point. Measured on the project's 2-core CI box
(``benchmarks/bench_render.py``, DGG with the paper's parameters): numpy reference ~630 us for one
state and ~16 us per state batched at B=1000; this kernel ~2.6 us for one state from Python (call
overhead included) and ~0.2 us per state at B=1000 -- about 240x and 80x faster. Pinocchio's
Python bindings doing the same law lean take ~15 us, MuJoCo's ~17 us.

The numpy path stays the *reference*: this module is tested against it to 1e-12
(``tests/test_fast_kernel.py``). Change the math there first, then here.

Same math, no per-concept code: kinematics by products of exponentials over ``parent``, joint
rates through ``motor_index``/``ratio`` (the coupling), the mass matrix from body Jacobians
(angular; linear velocity of each centre of mass) with the translational energy taken about the
fixed system centre of mass (``- P^T P / m``), the velocity terms by the Newton-Euler recursion with
zero accelerations projected on those Jacobians (so eq. 5 and 6 come out together), and

    q_ddot = M12^T (M12 M12^T)^-1 [tau_des - M11 Omega_dot - b_a]       (eq. 8, minimum norm)
    tau_m  = M21 Omega_dot + M22 q_ddot + b_m                          (eq. 6)

``(M12 M12^T)^-1`` comes from a symmetric 3x3 eigensolve (cyclic Jacobi, relatively accurate for
a positive semi-definite matrix), which also gives ``sigma_min/sigma_max`` of ``M12`` exactly as
``rendering.gram_inverse`` does. Any number of motors (the offset-mass prototype's four) goes
through the same path.

The kernels are compiled on first use with ``cache=True`` (a few seconds once; later processes
load the cached machine code from ``__pycache__``). The Python wrappers normalise inputs to
C-contiguous float64 so that exactly one specialisation of each kernel is ever compiled.

A :class:`FastRenderer` owns a scratch buffer: one instance must not be used from two threads at
once (make one per thread; they are cheap).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .rendering import DEFAULT_SINGULARITY_THRESHOLD, check_measure
from .tree import RigidBodyTree

_JIT = dict(cache=True, error_model="numpy", nogil=True)


# --------------------------------------------------------------------------------------------------
# scratch layout


@njit(**_JIT)
def _scratch_size(nb, N):
    """Floats in the scratch buffer for ``nb`` bodies and ``N = 3 + n`` generalized speeds."""
    return nb * (9 + 3 + 3 + 3 + 3 + 9) + 2 * nb * 3 * N + N * N + 2 * 3 * N + 6 * nb * 3 + 2 * N + 4 * 9


@njit(**_JIT)
def _views(buf, nb, N):
    """Carve the scratch buffer into the per-state work arrays (views, no allocation)."""
    o = 0
    R = buf[o:o + nb * 9].reshape((nb, 3, 3))
    o += nb * 9
    t = buf[o:o + nb * 3].reshape((nb, 3))
    o += nb * 3
    com = buf[o:o + nb * 3].reshape((nb, 3))
    o += nb * 3
    axis = buf[o:o + nb * 3].reshape((nb, 3))
    o += nb * 3
    origin = buf[o:o + nb * 3].reshape((nb, 3))
    o += nb * 3
    inertia = buf[o:o + nb * 9].reshape((nb, 3, 3))
    o += nb * 9
    Jw = buf[o:o + nb * 3 * N].reshape((nb, 3, N))
    o += nb * 3 * N
    Jv = buf[o:o + nb * 3 * N].reshape((nb, 3, N))
    o += nb * 3 * N
    M = buf[o:o + N * N].reshape((N, N))
    o += N * N
    P = buf[o:o + 3 * N].reshape((3, N))
    o += 3 * N
    A = buf[o:o + 3 * N].reshape((3, N))
    o += 3 * N
    nev = buf[o:o + 6 * nb * 3].reshape((6, nb, 3))   # w, dw, a_origin, a_com, force, moment
    o += 6 * nb * 3
    b = buf[o:o + N]
    o += N
    zero = buf[o:o + N]                               # zero accelerations for the bias
    o += N
    m33 = buf[o:o + 36].reshape((4, 3, 3))            # G, V (eigensolve), E, RI (kinematics)
    return R, t, com, axis, origin, inertia, Jw, Jv, M, P, A, nev, b, zero, m33


# --------------------------------------------------------------------------------------------------
# model kernels (mirror dynamics.kinematics / jacobians / mass_matrix / inverse_dynamics)


@njit(**_JIT)
def _kinematics(parent, motor, ratio, com0, inertia0, axis0, origin0, q,
                R, t, com, axis, origin, inertia, m33):
    nb = parent.shape[0]
    for a in range(3):
        for c in range(3):
            R[0, a, c] = 1.0 if a == c else 0.0
            inertia[0, a, c] = inertia0[0, a, c]
        t[0, a] = 0.0
        axis[0, a] = 0.0
        origin[0, a] = 0.0
        com[0, a] = com0[0, a]
    E, RI = m33[2], m33[3]
    for i in range(1, nb):
        p = parent[i]
        s = ratio[i] * q[motor[i]]
        sn = np.sin(s)
        cc = 1.0 - np.cos(s)
        x, y, z = axis0[i, 0], axis0[i, 1], axis0[i, 2]
        n2 = x * x + y * y + z * z
        # Rodrigues as the reference writes it: I + sin K + (1 - cos) K K, K K = a a^T - |a|^2 I
        E[0, 0] = 1.0 + cc * (x * x - n2)
        E[1, 1] = 1.0 + cc * (y * y - n2)
        E[2, 2] = 1.0 + cc * (z * z - n2)
        E[0, 1] = -sn * z + cc * x * y
        E[1, 0] = sn * z + cc * x * y
        E[0, 2] = sn * y + cc * x * z
        E[2, 0] = -sn * y + cc * x * z
        E[1, 2] = -sn * x + cc * y * z
        E[2, 1] = sn * x + cc * y * z
        o0, o1, o2 = origin0[i, 0], origin0[i, 1], origin0[i, 2]
        d0 = o0 - (E[0, 0] * o0 + E[0, 1] * o1 + E[0, 2] * o2)
        d1 = o1 - (E[1, 0] * o0 + E[1, 1] * o1 + E[1, 2] * o2)
        d2 = o2 - (E[2, 0] * o0 + E[2, 1] * o1 + E[2, 2] * o2)
        for a in range(3):
            Ra0, Ra1, Ra2 = R[p, a, 0], R[p, a, 1], R[p, a, 2]
            for c in range(3):
                R[i, a, c] = Ra0 * E[0, c] + Ra1 * E[1, c] + Ra2 * E[2, c]
            t[i, a] = Ra0 * d0 + Ra1 * d1 + Ra2 * d2 + t[p, a]
            axis[i, a] = Ra0 * x + Ra1 * y + Ra2 * z
            origin[i, a] = Ra0 * o0 + Ra1 * o1 + Ra2 * o2 + t[p, a]
        for a in range(3):
            com[i, a] = R[i, a, 0] * com0[i, 0] + R[i, a, 1] * com0[i, 1] + R[i, a, 2] * com0[i, 2] + t[i, a]
            for c in range(3):
                RI[a, c] = R[i, a, 0] * inertia0[i, 0, c] + R[i, a, 1] * inertia0[i, 1, c] + R[i, a, 2] * inertia0[i, 2, c]
        for a in range(3):
            for c in range(a, 3):
                v = RI[a, 0] * R[i, c, 0] + RI[a, 1] * R[i, c, 1] + RI[a, 2] * R[i, c, 2]
                inertia[i, a, c] = v
                inertia[i, c, a] = v


@njit(**_JIT)
def _jacobians(motor, ratio, anc, com, axis, origin, Jw, Jv):
    nb, N = Jw.shape[0], Jw.shape[2]
    for b in range(nb):
        for a in range(3):
            for c in range(N):
                Jw[b, a, c] = 0.0
                Jv[b, a, c] = 0.0
            Jw[b, a, a] = 1.0
        cx, cy, cz = com[b, 0], com[b, 1], com[b, 2]
        # -hat(com)
        Jv[b, 0, 1] = cz
        Jv[b, 0, 2] = -cy
        Jv[b, 1, 0] = -cz
        Jv[b, 1, 2] = cx
        Jv[b, 2, 0] = cy
        Jv[b, 2, 1] = -cx
        for j in range(1, nb):
            if anc[b, j]:
                col = 3 + motor[j]
                r = ratio[j]
                ax, ay, az = axis[j, 0], axis[j, 1], axis[j, 2]
                lx, ly, lz = cx - origin[j, 0], cy - origin[j, 1], cz - origin[j, 2]
                Jw[b, 0, col] += r * ax
                Jw[b, 1, col] += r * ay
                Jw[b, 2, col] += r * az
                Jv[b, 0, col] += r * (ay * lz - az * ly)
                Jv[b, 1, col] += r * (az * lx - ax * lz)
                Jv[b, 2, col] += r * (ax * ly - ay * lx)


@njit(**_JIT)
def _mass_matrix(mass, mtot, active, inertia, Jw, Jv, P, A, M):
    nb, N = Jw.shape[0], Jw.shape[2]
    for i in range(N):
        for j in range(N):
            M[i, j] = 0.0
        for a in range(3):
            P[a, i] = 0.0
    for b in range(nb):
        if not active[b]:
            continue
        m = mass[b]
        for a in range(3):
            for c in range(N):
                A[a, c] = inertia[b, a, 0] * Jw[b, 0, c] + inertia[b, a, 1] * Jw[b, 1, c] + inertia[b, a, 2] * Jw[b, 2, c]
                P[a, c] += m * Jv[b, a, c]
        for i in range(N):
            w0, w1, w2 = Jw[b, 0, i], Jw[b, 1, i], Jw[b, 2, i]
            v0, v1, v2 = m * Jv[b, 0, i], m * Jv[b, 1, i], m * Jv[b, 2, i]
            for j in range(i, N):
                M[i, j] += (w0 * A[0, j] + w1 * A[1, j] + w2 * A[2, j]
                            + v0 * Jv[b, 0, j] + v1 * Jv[b, 1, j] + v2 * Jv[b, 2, j])
    for i in range(N):
        for j in range(i, N):
            v = M[i, j] - (P[0, i] * P[0, j] + P[1, i] * P[1, j] + P[2, i] * P[2, j]) / mtot
            M[i, j] = v
            M[j, i] = v


@njit(**_JIT)
def _newton_euler(parent, motor, ratio, mass, mtot, active, com, axis, origin, inertia, Jw, Jv,
                  omega, qdot, domega, qddot, nev, tau):
    """Newton-Euler recursion and projection on the Jacobians: ``tau = [tau_a, tau_m]``."""
    nb, N = Jw.shape[0], Jw.shape[2]
    w, dw, ao, ac, f, mo = nev[0], nev[1], nev[2], nev[3], nev[4], nev[5]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(nb):
        if i == 0:
            for a in range(3):
                w[0, a] = omega[a]
                dw[0, a] = domega[a]
                ao[0, a] = 0.0
        else:
            p = parent[i]
            rate = ratio[i] * qdot[motor[i]]
            acc = ratio[i] * qddot[motor[i]]
            ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
            wx, wy, wz = w[p, 0], w[p, 1], w[p, 2]
            w[i, 0] = wx + ax * rate
            w[i, 1] = wy + ay * rate
            w[i, 2] = wz + az * rate
            dw[i, 0] = dw[p, 0] + (wy * az - wz * ay) * rate + ax * acc
            dw[i, 1] = dw[p, 1] + (wz * ax - wx * az) * rate + ay * acc
            dw[i, 2] = dw[p, 2] + (wx * ay - wy * ax) * rate + az * acc
            rx, ry, rz = origin[i, 0] - origin[p, 0], origin[i, 1] - origin[p, 1], origin[i, 2] - origin[p, 2]
            ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
            ex, ey, ez = dw[p, 0], dw[p, 1], dw[p, 2]
            ao[i, 0] = ao[p, 0] + (ey * rz - ez * ry) + (wy * uz - wz * uy)
            ao[i, 1] = ao[p, 1] + (ez * rx - ex * rz) + (wz * ux - wx * uz)
            ao[i, 2] = ao[p, 2] + (ex * ry - ey * rx) + (wx * uy - wy * ux)
        wx, wy, wz = w[i, 0], w[i, 1], w[i, 2]
        ex, ey, ez = dw[i, 0], dw[i, 1], dw[i, 2]
        rx, ry, rz = com[i, 0] - origin[i, 0], com[i, 1] - origin[i, 1], com[i, 2] - origin[i, 2]
        ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
        ac[i, 0] = ao[i, 0] + (ey * rz - ez * ry) + (wy * uz - wz * uy)
        ac[i, 1] = ao[i, 1] + (ez * rx - ex * rz) + (wz * ux - wx * uz)
        ac[i, 2] = ao[i, 2] + (ex * ry - ey * rx) + (wx * uy - wy * ux)
        m = mass[i]
        s0 += m * ac[i, 0]
        s1 += m * ac[i, 1]
        s2 += m * ac[i, 2]
    # acceleration of the frame origin that keeps the system centre of mass fixed
    g0, g1, g2 = -s0 / mtot, -s1 / mtot, -s2 / mtot
    for c in range(N):
        tau[c] = 0.0
    for i in range(nb):
        if not active[i]:
            continue
        m = mass[i]
        f0, f1, f2 = m * (ac[i, 0] + g0), m * (ac[i, 1] + g1), m * (ac[i, 2] + g2)
        wx, wy, wz = w[i, 0], w[i, 1], w[i, 2]
        h0 = inertia[i, 0, 0] * wx + inertia[i, 0, 1] * wy + inertia[i, 0, 2] * wz
        h1 = inertia[i, 1, 0] * wx + inertia[i, 1, 1] * wy + inertia[i, 1, 2] * wz
        h2 = inertia[i, 2, 0] * wx + inertia[i, 2, 1] * wy + inertia[i, 2, 2] * wz
        ex, ey, ez = dw[i, 0], dw[i, 1], dw[i, 2]
        m0 = inertia[i, 0, 0] * ex + inertia[i, 0, 1] * ey + inertia[i, 0, 2] * ez + (wy * h2 - wz * h1)
        m1 = inertia[i, 1, 0] * ex + inertia[i, 1, 1] * ey + inertia[i, 1, 2] * ez + (wz * h0 - wx * h2)
        m2 = inertia[i, 2, 0] * ex + inertia[i, 2, 1] * ey + inertia[i, 2, 2] * ez + (wx * h1 - wy * h0)
        for c in range(N):
            tau[c] += (Jw[i, 0, c] * m0 + Jw[i, 1, c] * m1 + Jw[i, 2, c] * m2
                       + Jv[i, 0, c] * f0 + Jv[i, 1, c] * f1 + Jv[i, 2, c] * f2)


@njit(**_JIT)
def _eigh3(G, V):
    """Cyclic Jacobi on the symmetric 3x3 ``G`` (overwritten: eigenvalues on its diagonal);
    eigenvectors in the columns of ``V``."""
    for a in range(3):
        for c in range(3):
            V[a, c] = 1.0 if a == c else 0.0
    for _sweep in range(50):
        if G[0, 1] == 0.0 and G[0, 2] == 0.0 and G[1, 2] == 0.0:
            break
        for k in range(3):
            p = 0 if k < 2 else 1
            q = 1 if k == 0 else 2
            r = 3 - p - q
            apq = G[p, q]
            if apq == 0.0:
                continue
            app, aqq = G[p, p], G[q, q]
            g = 100.0 * abs(apq)
            if abs(app) + g == abs(app) and abs(aqq) + g == abs(aqq):
                G[p, q] = 0.0
                G[q, p] = 0.0
                continue
            h = aqq - app
            if abs(h) + g == abs(h):
                tt = apq / h
            else:
                theta = 0.5 * h / apq
                tt = 1.0 / (abs(theta) + np.sqrt(1.0 + theta * theta))
                if theta < 0.0:
                    tt = -tt
            c = 1.0 / np.sqrt(1.0 + tt * tt)
            s = tt * c
            tau = s / (1.0 + c)
            G[p, p] = app - tt * apq
            G[q, q] = aqq + tt * apq
            G[p, q] = 0.0
            G[q, p] = 0.0
            arp, arq = G[r, p], G[r, q]
            G[r, p] = arp - s * (arq + tau * arp)
            G[p, r] = G[r, p]
            G[r, q] = arq + s * (arp - tau * arq)
            G[q, r] = G[r, q]
            for j in range(3):
                vjp, vjq = V[j, p], V[j, q]
                V[j, p] = vjp - s * (vjq + tau * vjp)
                V[j, q] = vjq + s * (vjp - tau * vjq)


@njit(**_JIT)
def _law(M, b, Ia, omega, domega, m33, q_ddot, tau_m, tau_des):
    """Eq. (7), (8) then (6) from ``M`` and the bias ``b``; returns ``sigma_min/sigma_max`` of M12."""
    N = M.shape[0]
    n = N - 3
    G, V = m33[0], m33[1]
    wx, wy, wz = omega[0], omega[1], omega[2]
    h0 = Ia[0, 0] * wx + Ia[0, 1] * wy + Ia[0, 2] * wz
    h1 = Ia[1, 0] * wx + Ia[1, 1] * wy + Ia[1, 2] * wz
    h2 = Ia[2, 0] * wx + Ia[2, 1] * wy + Ia[2, 2] * wz
    e0, e1, e2 = domega[0], domega[1], domega[2]
    tau_des[0] = Ia[0, 0] * e0 + Ia[0, 1] * e1 + Ia[0, 2] * e2 + (wy * h2 - wz * h1)
    tau_des[1] = Ia[1, 0] * e0 + Ia[1, 1] * e1 + Ia[1, 2] * e2 + (wz * h0 - wx * h2)
    tau_des[2] = Ia[2, 0] * e0 + Ia[2, 1] * e1 + Ia[2, 2] * e2 + (wx * h1 - wy * h0)
    rhs0 = tau_des[0] - (M[0, 0] * e0 + M[0, 1] * e1 + M[0, 2] * e2) - b[0]
    rhs1 = tau_des[1] - (M[1, 0] * e0 + M[1, 1] * e1 + M[1, 2] * e2) - b[1]
    rhs2 = tau_des[2] - (M[2, 0] * e0 + M[2, 1] * e1 + M[2, 2] * e2) - b[2]
    for a in range(3):
        for c in range(a, 3):
            v = 0.0
            for k in range(3, N):
                v += M[a, k] * M[c, k]
            G[a, c] = v
            G[c, a] = v
    _eigh3(G, V)
    lmin = np.inf
    lmax = -np.inf
    for k in range(3):
        lam = max(G[k, k], 0.0)
        G[k, k] = lam
        lmin = min(lmin, lam)
        lmax = max(lmax, lam)
    measure = np.sqrt(lmin / (lmax if lmax > 0.0 else 1.0))
    # y = V diag(1/lam) V^T rhs  (= (M12 M12^T)^-1 rhs; infinite where a direction is lost)
    y0 = 0.0
    y1 = 0.0
    y2 = 0.0
    for k in range(3):
        lam = G[k, k]
        inv = 1.0 / lam if lam > 0.0 else np.inf
        z = (V[0, k] * rhs0 + V[1, k] * rhs1 + V[2, k] * rhs2) * inv
        y0 += V[0, k] * z
        y1 += V[1, k] * z
        y2 += V[2, k] * z
    for i in range(n):
        q_ddot[i] = M[0, 3 + i] * y0 + M[1, 3 + i] * y1 + M[2, 3 + i] * y2
    for i in range(n):
        v = M[3 + i, 0] * e0 + M[3 + i, 1] * e1 + M[3 + i, 2] * e2 + b[3 + i]
        for k in range(n):
            v += M[3 + i, 3 + k] * q_ddot[k]
        tau_m[i] = v
    return measure


@njit(**_JIT)
def _render_state(parent, motor, ratio, mass, mtot, active, com0, inertia0, axis0, origin0, anc, Ia,
                  q, omega, q_dot, domega, ws, q_ddot, tau_m, tau_des):
    R, t, com, axis, origin, inertia, Jw, Jv, M, P, A, nev, b, zero, m33 = ws
    _kinematics(parent, motor, ratio, com0, inertia0, axis0, origin0, q, R, t, com, axis, origin, inertia, m33)
    _jacobians(motor, ratio, anc, com, axis, origin, Jw, Jv)
    _mass_matrix(mass, mtot, active, inertia, Jw, Jv, P, A, M)
    for k in range(zero.shape[0]):
        zero[k] = 0.0
    _newton_euler(parent, motor, ratio, mass, mtot, active, com, axis, origin, inertia, Jw, Jv,
                  omega, q_dot, zero, zero, nev, b)
    return _law(M, b, Ia, omega, domega, m33, q_ddot, tau_m, tau_des)


# --------------------------------------------------------------------------------------------------
# entry points (one compiled specialisation each: all arrays C-contiguous float64 / int64 / bool)


@njit(**_JIT)
def _render_one(parent, motor, ratio, mass, mtot, active, com0, inertia0, axis0, origin0, anc, Ia,
                q, omega, q_dot, domega, buf):
    nb, n = parent.shape[0], q.shape[0]
    ws = _views(buf, nb, n + 3)
    q_ddot = np.empty(n)
    tau_m = np.empty(n)
    tau_des = np.empty(3)
    measure = _render_state(parent, motor, ratio, mass, mtot, active, com0, inertia0, axis0, origin0,
                            anc, Ia, q, omega, q_dot, domega, ws, q_ddot, tau_m, tau_des)
    return q_ddot, tau_m, tau_des, measure


@njit(**_JIT)
def _render_batch(parent, motor, ratio, mass, mtot, active, com0, inertia0, axis0, origin0, anc, Ia,
                  Q, OMEGA, QDOT, DOMEGA):
    nb, B, n = parent.shape[0], Q.shape[0], Q.shape[1]
    N = n + 3
    buf = np.empty(_scratch_size(nb, N))
    ws = _views(buf, nb, N)
    q_ddot = np.empty((B, n))
    tau_m = np.empty((B, n))
    tau_des = np.empty((B, 3))
    measure = np.empty(B)
    for k in range(B):
        measure[k] = _render_state(parent, motor, ratio, mass, mtot, active, com0, inertia0, axis0,
                                   origin0, anc, Ia, Q[k], OMEGA[k], QDOT[k], DOMEGA[k], ws,
                                   q_ddot[k], tau_m[k], tau_des[k])
    return q_ddot, tau_m, tau_des, measure


@njit(**_JIT)
def _inverse_dynamics_batch(parent, motor, ratio, mass, mtot, active, com0, inertia0, axis0, origin0,
                            anc, Q, OMEGA, QDOT, DOMEGA, QDDOT):
    nb, B, n = parent.shape[0], Q.shape[0], Q.shape[1]
    N = n + 3
    buf = np.empty(_scratch_size(nb, N))
    R, t, com, axis, origin, inertia, Jw, Jv, M, P, A, nev, b, zero, m33 = _views(buf, nb, N)
    tau = np.empty((B, N))
    for k in range(B):
        _kinematics(parent, motor, ratio, com0, inertia0, axis0, origin0, Q[k],
                    R, t, com, axis, origin, inertia, m33)
        _jacobians(motor, ratio, anc, com, axis, origin, Jw, Jv)
        _newton_euler(parent, motor, ratio, mass, mtot, active, com, axis, origin, inertia, Jw, Jv,
                      OMEGA[k], QDOT[k], DOMEGA[k], QDDOT[k], nev, tau[k])
    return tau


# --------------------------------------------------------------------------------------------------
# Python API


class FastRenderer:
    """The rendering law (eq. 7-8, then 6) of one device and one rendered inertia, compiled.

    ``tree`` is any :class:`RigidBodyTree`; ``inertia_a`` the 3x3 inertia to render (frame
    coordinates); ``threshold`` the singularity threshold on ``sigma_min/sigma_max`` of M12 (``None``
    disables the check: the measure is returned and the accelerations may be non-finite).
    Results agree with :func:`igen_cli.model.rendering.render` to rounding.
    """

    def __init__(self, tree: RigidBodyTree, inertia_a, threshold: float | None = DEFAULT_SINGULARITY_THRESHOLD):
        Ia = np.array(inertia_a, dtype=np.float64)
        if Ia.shape != (3, 3):
            raise ValueError(f"inertia_a: expected a 3x3 matrix, got shape {Ia.shape}")
        self.tree = tree
        self.threshold = None if threshold is None else float(threshold)
        self.n = tree.n_motors
        self.nb = len(tree.bodies)
        c = np.ascontiguousarray
        inertia0 = c(tree.inertia0, dtype=np.float64)
        mass = c(tree.mass, dtype=np.float64)
        active = c((mass != 0.0) | np.any(inertia0.reshape(self.nb, 9) != 0.0, axis=1), dtype=np.bool_)
        # joint 0 (the frame) has no motor: index 0 and ratio 0 keep the kernels branch-free
        motor = c(np.where(tree.motor_index < 0, 0, tree.motor_index), dtype=np.int64)
        self._tree_args = (
            c(tree.parent, dtype=np.int64), motor, c(tree.ratio, dtype=np.float64), mass,
            float(mass.sum()), active, c(tree.com0, dtype=np.float64), inertia0,
            c(tree.axis0, dtype=np.float64), c(tree.origin0, dtype=np.float64),
            c(tree.ancestors, dtype=np.bool_),
        )
        self.inertia_a = Ia
        self._buf = np.zeros(_scratch_size(self.nb, self.n + 3))

    # -- one state -------------------------------------------------------------------------------

    def render_one(self, q, omega_B, q_dot, domega_B):
        """Eq. (7)-(8), (6) at one state: ``(q_ddot (n,), tau_m (n,), tau_des (3,), measure)``.

        Raises :class:`~igen_cli.errors.SingularityError` when ``measure < threshold``."""
        f64 = np.float64
        q = np.ascontiguousarray(q, dtype=f64)
        omega_B = np.ascontiguousarray(omega_B, dtype=f64)
        q_dot = np.ascontiguousarray(q_dot, dtype=f64)
        domega_B = np.ascontiguousarray(domega_B, dtype=f64)
        n = self.n
        if q.shape != (n,) or q_dot.shape != (n,) or omega_B.shape != (3,) or domega_B.shape != (3,):
            raise ValueError(f"render_one: expected q, q_dot ({n},) and omega_B, domega_B (3,), got "
                             f"{q.shape}, {q_dot.shape}, {omega_B.shape}, {domega_B.shape}")
        out = _render_one(*self._tree_args, self.inertia_a, q, omega_B, q_dot, domega_B, self._buf)
        thr = self.threshold
        if thr is not None and not out[3] >= thr:
            check_measure(out[3], thr, q)
        return out

    # -- batches ---------------------------------------------------------------------------------

    def _batch(self, name, *arrays_and_tails):
        arrays = []
        lead = None
        for (x, tail, what) in arrays_and_tails:
            a = np.ascontiguousarray(x, dtype=np.float64)
            if a.ndim < 1 or a.shape[-1] != tail:
                raise ValueError(f"{name}: {what} must have shape (..., {tail}), got {a.shape}")
            if lead is None:
                lead = a.shape[:-1]
            elif a.shape[:-1] != lead:
                raise ValueError(f"{name}: {what} has leading shape {a.shape[:-1]}, expected {lead}")
            arrays.append(a.reshape(-1, tail))
        return lead, arrays

    def render_batch(self, q, omega_B, q_dot, domega_B):
        """:meth:`render_one` over a batch: ``q (B, n), omega_B (B, 3), q_dot (B, n),
        domega_B (B, 3)`` (any common leading shape) -> results with that leading shape.

        Raises :class:`~igen_cli.errors.SingularityError` naming the first state below threshold."""
        n = self.n
        lead, (Q, W, QD, DW) = self._batch("render_batch", (q, n, "q"), (omega_B, 3, "omega_B"),
                                           (q_dot, n, "q_dot"), (domega_B, 3, "domega_B"))
        q_ddot, tau_m, tau_des, measure = _render_batch(*self._tree_args, self.inertia_a, Q, W, QD, DW)
        if self.threshold is not None:
            check_measure(measure, self.threshold, Q)
        return (q_ddot.reshape(lead + (n,)), tau_m.reshape(lead + (n,)), tau_des.reshape(lead + (3,)),
                measure.reshape(lead))

    def inverse_dynamics_batch(self, q, omega_B, q_dot, domega_B, q_ddot):
        """Eq. (5) and (6) by Newton-Euler for a batch: ``tau (..., 3 + n) = [tau_a, tau_m]``, as
        :func:`igen_cli.model.dynamics.inverse_dynamics` (independent of ``inertia_a``)."""
        n = self.n
        lead, (Q, W, QD, DW, QDD) = self._batch(
            "inverse_dynamics_batch", (q, n, "q"), (omega_B, 3, "omega_B"), (q_dot, n, "q_dot"),
            (domega_B, 3, "domega_B"), (q_ddot, n, "q_ddot"))
        tau = _inverse_dynamics_batch(*self._tree_args, Q, W, QD, DW, QDD)
        return tau.reshape(lead + (n + 3,))

    def warmup(self):
        """Compile (or load from the cache) every kernel now; returns ``self``."""
        z, z3 = np.zeros(self.n), np.zeros(3)
        thr, self.threshold = self.threshold, None
        try:
            self.render_one(z, z3, z, z3)
            self.render_batch(z[None], z3[None], z[None], z3[None])
            self.inverse_dynamics_batch(z[None], z3[None], z[None], z3[None], z[None])
        finally:
            self.threshold = thr
        return self
