"""Compiled kernel of the rendering law (paper, eq. 5-8) over the generic rigid-body tree.

Why it exists: the numpy path (``dynamics.py`` / ``rendering.py``) is batched and readable but pays
numpy's per-call overhead on tiny arrays, so one state costs hundreds of microseconds: too slow for a
control loop or for a simulation that evaluates the law at every step. This module runs the same
math in one numba kernel per entry point. SPEEDUP_NOTE

The numpy path is the *reference*: ``tests/test_fast_kernel.py`` holds this kernel to it at 1e-12
on random states of every built-in concept. Change the math there first, then here.

Same math, no per-concept code. Everything is in frame coordinates B, as in ``dynamics``:

* kinematics: products of exponentials down ``parent``; joint angle = ``ratio * q[motor_index]``
  (the ``coupling``), so several joints may share a motor;
* mass matrix: eq. (2)'s ``sum_b Jw_b^T I_b Jw_b + m_b Jv_b^T Jv_b - P^T P / m`` (translational
  energy about the fixed system centre of mass, ``P = sum_b m_b Jv_b``). The Jacobian columns of a
  joint are a unit twist (axis ``a``, point ``o``), so the sum over the bodies below a joint is
  grouped into that subtree's composite inertia (mass, first moment, inertia about the frame origin)
  once, the composite-rigid-body grouping Pinocchio's ``crba`` uses: the same sum, evaluated in
  O(depth) per column instead of O(bodies x columns^2). ``ancestors`` is the walk up ``parent``;
* velocity terms ``b`` (eq. 5-6 at zero accelerations) and :meth:`FastRenderer.inverse_dynamics_batch`:
  the Newton-Euler recursion of ``dynamics.inverse_dynamics`` (accelerations down the tree, the
  frame-origin acceleration that keeps the centre of mass fixed, d'Alembert wrenches), the
  projection on the partial velocities done as a sweep of subtree wrench sums back up the tree;
* the law, exactly as ``rendering.render``::

      q_ddot = M12^T (M12 M12^T)^-1 [tau_des - M11 Omega_dot - b_a]       (eq. 7-8, minimum norm)
      tau_m  = M21 Omega_dot + M22 q_ddot + b_m                          (eq. 6)

  with ``(M12 M12^T)^-1 = V diag(1/lambda) V^T`` from a symmetric 3x3 eigensolve that also gives
  the singularity measure ``sqrt(lambda_min / lambda_max) = sigma_min/sigma_max`` of ``M12``, as
  ``rendering.gram_inverse``. The eigensolve is closed form (the most separated eigenvalue by the
  trigonometric formula, its eigenvector by cross products, the remaining 2x2 block by one Jacobi
  rotation), accurate to rounding times ``|G|`` like LAPACK's ``eigh`` even for repeated
  eigenvalues. Any number of motors (the offset-mass prototype's four) goes the same way.

The kernels compile on first use with ``cache=True`` (seconds, once; later processes load the
machine code from ``__pycache__``). The wrappers hand them C-contiguous float64 arrays only, so each
kernel is compiled for exactly one signature.

A :class:`FastRenderer` owns a scratch buffer: do not share one instance between threads (make one
per thread; they are cheap).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .rendering import DEFAULT_SINGULARITY_THRESHOLD, check_measure
from .tree import RigidBodyTree

_JIT = dict(cache=True, error_model="numpy", nogil=True)


# --------------------------------------------------------------------------------------------------
# scratch layout: one float buffer carved into views (no allocation in the per-state path)


@njit(**_JIT)
def _scratch_size(nb, N):
    """Floats of scratch for ``nb`` bodies and ``N = 3 + n`` generalized speeds."""
    return nb * 69 + nb + N * N + 3 * N + 2 * N + 4 * 9 + 3


@njit(**_JIT)
def _views(buf, nb, N):
    o = 0
    R = buf[o:o + nb * 9].reshape((nb, 3, 3))
    o += nb * 9
    inertia = buf[o:o + nb * 9].reshape((nb, 3, 3))
    o += nb * 9
    Js = buf[o:o + nb * 9].reshape((nb, 3, 3))          # composite inertia about the frame origin
    o += nb * 9
    v3 = buf[o:o + nb * 42].reshape((14, nb, 3))
    o += nb * 42
    ms = buf[o:o + nb]                                  # composite mass
    o += nb
    M = buf[o:o + N * N].reshape((N, N))
    o += N * N
    P = buf[o:o + 3 * N].reshape((3, N))
    o += 3 * N
    b = buf[o:o + N]
    o += N
    zero = buf[o:o + N]
    o += N
    m33 = buf[o:o + 36].reshape((4, 3, 3))             # E, RI (kinematics); G, V (eigensolve)
    o += 36
    lam = buf[o:o + 3]
    return R, inertia, Js, v3, ms, M, P, b, zero, m33, lam


# --------------------------------------------------------------------------------------------------
# model kernels


@njit(**_JIT)
def _kinematics(parent, motor, ratio, has_inertia, com0, inertia0, axis0, origin0, q,
                R, t, com, axis, origin, inertia, E, RI):
    """``dynamics.kinematics`` for one state."""
    nb = parent.shape[0]
    for a in range(3):
        for c in range(3):
            R[0, a, c] = 1.0 if a == c else 0.0
            inertia[0, a, c] = inertia0[0, a, c]
        t[0, a] = 0.0
        axis[0, a] = 0.0
        origin[0, a] = 0.0
        com[0, a] = com0[0, a]
    for i in range(1, nb):
        p = parent[i]
        s = ratio[i] * q[motor[i]]
        sn = np.sin(s)
        cc = 1.0 - np.cos(s)
        x, y, z = axis0[i, 0], axis0[i, 1], axis0[i, 2]
        n2 = x * x + y * y + z * z
        # Rodrigues as the reference writes it: I + sin K + (1 - cos) K K, with K K = a a^T - |a|^2 I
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
        if has_inertia[i]:
            for a in range(3):
                for c in range(3):
                    RI[a, c] = (R[i, a, 0] * inertia0[i, 0, c] + R[i, a, 1] * inertia0[i, 1, c]
                                + R[i, a, 2] * inertia0[i, 2, c])
            for a in range(3):
                for c in range(a, 3):
                    v = RI[a, 0] * R[i, c, 0] + RI[a, 1] * R[i, c, 1] + RI[a, 2] * R[i, c, 2]
                    inertia[i, a, c] = v
                    inertia[i, c, a] = v
        else:
            for a in range(3):
                for c in range(3):
                    inertia[i, a, c] = 0.0


@njit(**_JIT)
def _mass_matrix(parent, motor, ratio, mass, mtot, com, axis, origin, inertia,
                 ms, hs, Js, v0, L, H, P, M):
    """``dynamics.mass_matrix`` for one state, the Jacobian sum grouped by subtree."""
    nb, N = parent.shape[0], M.shape[0]
    # own mass, first moment and inertia about the frame origin of every body ...
    for i in range(nb):
        m = mass[i]
        cx, cy, cz = com[i, 0], com[i, 1], com[i, 2]
        ms[i] = m
        hs[i, 0], hs[i, 1], hs[i, 2] = m * cx, m * cy, m * cz
        c2 = cx * cx + cy * cy + cz * cz
        Js[i, 0, 0] = inertia[i, 0, 0] + m * (c2 - cx * cx)
        Js[i, 1, 1] = inertia[i, 1, 1] + m * (c2 - cy * cy)
        Js[i, 2, 2] = inertia[i, 2, 2] + m * (c2 - cz * cz)
        Js[i, 0, 1] = Js[i, 1, 0] = inertia[i, 0, 1] - m * cx * cy
        Js[i, 0, 2] = Js[i, 2, 0] = inertia[i, 0, 2] - m * cx * cz
        Js[i, 1, 2] = Js[i, 2, 1] = inertia[i, 1, 2] - m * cy * cz
    # ... summed over subtrees (children come after their parent)
    for i in range(nb - 1, 0, -1):
        p = parent[i]
        ms[p] += ms[i]
        for a in range(3):
            hs[p, a] += hs[i, a]
            for c in range(3):
                Js[p, a, c] += Js[i, a, c]
    # momentum (linear L, angular about the origin H) of each joint's subtree for a unit joint
    # rate: velocity field v(x) = v0 + a x x, v0 = o x a
    for j in range(1, nb):
        ax, ay, az = axis[j, 0], axis[j, 1], axis[j, 2]
        ox, oy, oz = origin[j, 0], origin[j, 1], origin[j, 2]
        vx, vy, vz = oy * az - oz * ay, oz * ax - ox * az, ox * ay - oy * ax
        v0[j, 0], v0[j, 1], v0[j, 2] = vx, vy, vz
        m = ms[j]
        hx, hy, hz = hs[j, 0], hs[j, 1], hs[j, 2]
        L[j, 0] = m * vx + (ay * hz - az * hy)
        L[j, 1] = m * vy + (az * hx - ax * hz)
        L[j, 2] = m * vz + (ax * hy - ay * hx)
        H[j, 0] = Js[j, 0, 0] * ax + Js[j, 0, 1] * ay + Js[j, 0, 2] * az + (hy * vz - hz * vy)
        H[j, 1] = Js[j, 1, 0] * ax + Js[j, 1, 1] * ay + Js[j, 1, 2] * az + (hz * vx - hx * vz)
        H[j, 2] = Js[j, 2, 0] * ax + Js[j, 2, 1] * ay + Js[j, 2, 2] * az + (hx * vy - hy * vx)
    for i in range(N):
        for c in range(N):
            M[i, c] = 0.0
    # frame columns: the twists e_k through the origin; their subtree is the whole device
    hx, hy, hz = hs[0, 0], hs[0, 1], hs[0, 2]
    for a in range(3):
        for c in range(3):
            M[a, c] = Js[0, a, c]
    P[0, 0], P[1, 0], P[2, 0] = 0.0, -hz, hy       # e_x x h
    P[0, 1], P[1, 1], P[2, 1] = hz, 0.0, -hx       # e_y x h
    P[0, 2], P[1, 2], P[2, 2] = -hy, hx, 0.0       # e_z x h
    for c in range(3, N):
        P[0, c] = 0.0
        P[1, c] = 0.0
        P[2, c] = 0.0
    # joint columns, mapped onto the motors through the coupling
    for j in range(1, nb):
        cj = 3 + motor[j]
        rj = ratio[j]
        for a in range(3):
            M[a, cj] += rj * H[j, a]
            P[a, cj] += rj * L[j, a]
        i = j
        while i > 0:          # the ancestors of j, itself included
            ci = 3 + motor[i]
            val = ratio[i] * rj * (axis[i, 0] * H[j, 0] + axis[i, 1] * H[j, 1] + axis[i, 2] * H[j, 2]
                                   + v0[i, 0] * L[j, 0] + v0[i, 1] * L[j, 1] + v0[i, 2] * L[j, 2])
            M[ci, cj] += val
            if i != j:
                M[cj, ci] += val
            i = parent[i]
    # translational energy about the system centre of mass
    for i in range(N):
        for c in range(i, N):
            v = M[i, c] - (P[0, i] * P[0, c] + P[1, i] * P[1, c] + P[2, i] * P[2, c]) / mtot
            M[i, c] = v
            M[c, i] = v


@njit(**_JIT)
def _newton_euler(parent, motor, ratio, mass, mtot, active, com, axis, origin, inertia,
                  omega, qdot, domega, qddot, w, dw, ao, ac, F, Nm, tau):
    """``dynamics.inverse_dynamics`` for one state: ``tau = [tau_a, tau_m]``."""
    nb, N = parent.shape[0], tau.shape[0]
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
        m = mass[i]
        if m != 0.0:
            wx, wy, wz = w[i, 0], w[i, 1], w[i, 2]
            ex, ey, ez = dw[i, 0], dw[i, 1], dw[i, 2]
            rx, ry, rz = com[i, 0] - origin[i, 0], com[i, 1] - origin[i, 1], com[i, 2] - origin[i, 2]
            ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
            ac[i, 0] = ao[i, 0] + (ey * rz - ez * ry) + (wy * uz - wz * uy)
            ac[i, 1] = ao[i, 1] + (ez * rx - ex * rz) + (wz * ux - wx * uz)
            ac[i, 2] = ao[i, 2] + (ex * ry - ey * rx) + (wx * uy - wy * ux)
            s0 += m * ac[i, 0]
            s1 += m * ac[i, 1]
            s2 += m * ac[i, 2]
    # acceleration of the frame origin that keeps the system centre of mass fixed
    g0, g1, g2 = -s0 / mtot, -s1 / mtot, -s2 / mtot
    # d'Alembert wrench of each body about the frame origin (force F, moment Nm)
    for i in range(nb):
        if not active[i]:
            for a in range(3):
                F[i, a] = 0.0
                Nm[i, a] = 0.0
            continue
        m = mass[i]
        f0, f1, f2 = 0.0, 0.0, 0.0
        if m != 0.0:
            f0, f1, f2 = m * (ac[i, 0] + g0), m * (ac[i, 1] + g1), m * (ac[i, 2] + g2)
        wx, wy, wz = w[i, 0], w[i, 1], w[i, 2]
        h0 = inertia[i, 0, 0] * wx + inertia[i, 0, 1] * wy + inertia[i, 0, 2] * wz
        h1 = inertia[i, 1, 0] * wx + inertia[i, 1, 1] * wy + inertia[i, 1, 2] * wz
        h2 = inertia[i, 2, 0] * wx + inertia[i, 2, 1] * wy + inertia[i, 2, 2] * wz
        ex, ey, ez = dw[i, 0], dw[i, 1], dw[i, 2]
        cx, cy, cz = com[i, 0], com[i, 1], com[i, 2]
        F[i, 0], F[i, 1], F[i, 2] = f0, f1, f2
        Nm[i, 0] = (inertia[i, 0, 0] * ex + inertia[i, 0, 1] * ey + inertia[i, 0, 2] * ez
                    + (wy * h2 - wz * h1) + (cy * f2 - cz * f1))
        Nm[i, 1] = (inertia[i, 1, 0] * ex + inertia[i, 1, 1] * ey + inertia[i, 1, 2] * ez
                    + (wz * h0 - wx * h2) + (cz * f0 - cx * f2))
        Nm[i, 2] = (inertia[i, 2, 0] * ex + inertia[i, 2, 1] * ey + inertia[i, 2, 2] * ez
                    + (wx * h1 - wy * h0) + (cx * f1 - cy * f0))
    # projection on the partial velocities: subtree wrench sums, leaves to root
    for c in range(3, N):
        tau[c] = 0.0
    for i in range(nb - 1, 0, -1):
        ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
        ox, oy, oz = origin[i, 0], origin[i, 1], origin[i, 2]
        fx, fy, fz = F[i, 0], F[i, 1], F[i, 2]
        tau[3 + motor[i]] += ratio[i] * (ax * (Nm[i, 0] - (oy * fz - oz * fy))
                                         + ay * (Nm[i, 1] - (oz * fx - ox * fz))
                                         + az * (Nm[i, 2] - (ox * fy - oy * fx)))
        p = parent[i]
        for a in range(3):
            F[p, a] += F[i, a]
            Nm[p, a] += Nm[i, a]
    for a in range(3):
        tau[a] = Nm[0, a]


@njit(**_JIT)
def _eigsym3(G, V, lam):
    """Eigenvalues ``lam`` and eigenvectors (columns of ``V``) of the symmetric 3x3 ``G``."""
    a00, a01, a02, a11, a12, a22 = G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2], G[2, 2]
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)
    if p2 == 0.0:
        for a in range(3):
            lam[a] = q
            for c in range(3):
                V[a, c] = 1.0 if a == c else 0.0
        return
    p = np.sqrt(p2 / 6.0)
    ip = 1.0 / p
    c00, c11, c22, c01, c02, c12 = b00 * ip, b11 * ip, b22 * ip, a01 * ip, a02 * ip, a12 * ip
    r = 0.5 * (c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02) + c02 * (c01 * c12 - c11 * c02))
    r = min(1.0, max(-1.0, r))
    phi = np.arccos(r) / 3.0
    # the eigenvalue farthest from the other two (minus q): the largest when r >= 0, else the smallest
    if r >= 0.0:
        l1 = 2.0 * p * np.cos(phi)
    else:
        l1 = 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    # its eigenvector: the longest cross product of two rows of G - (q + l1) I (rank 2)
    d0, d1, d2 = b00 - l1, b11 - l1, b22 - l1
    x0, x1, x2 = a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01
    y0, y1, y2 = a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02
    z0, z1, z2 = d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02
    nx, ny, nz = x0 * x0 + x1 * x1 + x2 * x2, y0 * y0 + y1 * y1 + y2 * y2, z0 * z0 + z1 * z1 + z2 * z2
    if nx >= ny and nx >= nz:
        s = 1.0 / np.sqrt(nx)
        v0, v1, v2 = x0 * s, x1 * s, x2 * s
    elif ny >= nz:
        s = 1.0 / np.sqrt(ny)
        v0, v1, v2 = y0 * s, y1 * s, y2 * s
    else:
        s = 1.0 / np.sqrt(nz)
        v0, v1, v2 = z0 * s, z1 * s, z2 * s
    # an orthonormal basis (u, w) of its complement, and G restricted to it (2x2)
    if abs(v0) > abs(v1):
        s = 1.0 / np.sqrt(v0 * v0 + v2 * v2)
        u0, u1, u2 = -v2 * s, 0.0, v0 * s
    else:
        s = 1.0 / np.sqrt(v1 * v1 + v2 * v2)
        u0, u1, u2 = 0.0, v2 * s, -v1 * s
    w0, w1, w2 = v1 * u2 - v2 * u1, v2 * u0 - v0 * u2, v0 * u1 - v1 * u0
    gu0 = a00 * u0 + a01 * u1 + a02 * u2
    gu1 = a01 * u0 + a11 * u1 + a12 * u2
    gu2 = a02 * u0 + a12 * u1 + a22 * u2
    gw0 = a00 * w0 + a01 * w1 + a02 * w2
    gw1 = a01 * w0 + a11 * w1 + a12 * w2
    gw2 = a02 * w0 + a12 * w1 + a22 * w2
    s00 = u0 * gu0 + u1 * gu1 + u2 * gu2
    s01 = w0 * gu0 + w1 * gu1 + w2 * gu2
    s11 = w0 * gw0 + w1 * gw1 + w2 * gw2
    # the first eigenvalue as a Rayleigh quotient, the 2x2 block by one Jacobi rotation
    lam[0] = (v0 * (a00 * v0 + a01 * v1 + a02 * v2) + v1 * (a01 * v0 + a11 * v1 + a12 * v2)
              + v2 * (a02 * v0 + a12 * v1 + a22 * v2))
    if s01 == 0.0:
        c, sn, tt = 1.0, 0.0, 0.0
    else:
        theta = 0.5 * (s11 - s00) / s01
        tt = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
        if theta < 0.0:
            tt = -tt
        c = 1.0 / np.sqrt(tt * tt + 1.0)
        sn = tt * c
    lam[1] = s00 - tt * s01
    lam[2] = s11 + tt * s01
    V[0, 0], V[1, 0], V[2, 0] = v0, v1, v2
    V[0, 1], V[1, 1], V[2, 1] = c * u0 - sn * w0, c * u1 - sn * w1, c * u2 - sn * w2
    V[0, 2], V[1, 2], V[2, 2] = sn * u0 + c * w0, sn * u1 + c * w1, sn * u2 + c * w2


@njit(**_JIT)
def _law(M, b, Ia, omega, domega, G, V, lam, q_ddot, tau_m, tau_des):
    """Eq. (7), (8) then (6) from ``M`` and the bias ``b``; returns ``sigma_min/sigma_max`` of M12."""
    N = M.shape[0]
    n = N - 3
    wx, wy, wz = omega[0], omega[1], omega[2]
    h0 = Ia[0, 0] * wx + Ia[0, 1] * wy + Ia[0, 2] * wz
    h1 = Ia[1, 0] * wx + Ia[1, 1] * wy + Ia[1, 2] * wz
    h2 = Ia[2, 0] * wx + Ia[2, 1] * wy + Ia[2, 2] * wz
    e0, e1, e2 = domega[0], domega[1], domega[2]
    t0 = Ia[0, 0] * e0 + Ia[0, 1] * e1 + Ia[0, 2] * e2 + (wy * h2 - wz * h1)
    t1 = Ia[1, 0] * e0 + Ia[1, 1] * e1 + Ia[1, 2] * e2 + (wz * h0 - wx * h2)
    t2 = Ia[2, 0] * e0 + Ia[2, 1] * e1 + Ia[2, 2] * e2 + (wx * h1 - wy * h0)
    tau_des[0], tau_des[1], tau_des[2] = t0, t1, t2
    rhs0 = t0 - (M[0, 0] * e0 + M[0, 1] * e1 + M[0, 2] * e2) - b[0]
    rhs1 = t1 - (M[1, 0] * e0 + M[1, 1] * e1 + M[1, 2] * e2) - b[1]
    rhs2 = t2 - (M[2, 0] * e0 + M[2, 1] * e1 + M[2, 2] * e2) - b[2]
    for a in range(3):
        for c in range(a, 3):
            v = 0.0
            for k in range(3, N):
                v += M[a, k] * M[c, k]
            G[a, c] = v
            G[c, a] = v
    _eigsym3(G, V, lam)
    lmin = np.inf
    lmax = -np.inf
    for k in range(3):
        lk = max(lam[k], 0.0)
        lam[k] = lk
        lmin = min(lmin, lk)
        lmax = max(lmax, lk)
    measure = np.sqrt(lmin / (lmax if lmax > 0.0 else 1.0))
    # y = V diag(1/lam) V^T rhs = (M12 M12^T)^-1 rhs, infinite along a lost direction
    y0 = 0.0
    y1 = 0.0
    y2 = 0.0
    for k in range(3):
        lk = lam[k]
        z = (V[0, k] * rhs0 + V[1, k] * rhs1 + V[2, k] * rhs2) * (1.0 / lk if lk > 0.0 else np.inf)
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
def _render_state(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0,
                  origin0, Ia, q, omega, q_dot, domega, ws, q_ddot, tau_m, tau_des):
    R, inertia, Js, v3, ms, M, P, b, zero, m33, lam = ws
    t, com, axis, origin, hs, v0, L, H = v3[0], v3[1], v3[2], v3[3], v3[4], v3[5], v3[6], v3[7]
    w, dw, ao, ac, F, Nm = v3[8], v3[9], v3[10], v3[11], v3[12], v3[13]
    _kinematics(parent, motor, ratio, has_inertia, com0, inertia0, axis0, origin0, q,
                R, t, com, axis, origin, inertia, m33[0], m33[1])
    _mass_matrix(parent, motor, ratio, mass, mtot, com, axis, origin, inertia, ms, hs, Js, v0, L, H, P, M)
    for k in range(zero.shape[0]):
        zero[k] = 0.0
    _newton_euler(parent, motor, ratio, mass, mtot, active, com, axis, origin, inertia,
                  omega, q_dot, zero, zero, w, dw, ao, ac, F, Nm, b)
    return _law(M, b, Ia, omega, domega, m33[2], m33[3], lam, q_ddot, tau_m, tau_des)


# --------------------------------------------------------------------------------------------------
# entry points


@njit(**_JIT)
def _render_one(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0,
                origin0, Ia, q, omega, q_dot, domega, buf):
    nb, n = parent.shape[0], q.shape[0]
    ws = _views(buf, nb, n + 3)
    q_ddot = np.empty(n)
    tau_m = np.empty(n)
    tau_des = np.empty(3)
    measure = _render_state(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0,
                            axis0, origin0, Ia, q, omega, q_dot, domega, ws, q_ddot, tau_m, tau_des)
    return q_ddot, tau_m, tau_des, measure


@njit(**_JIT)
def _render_batch(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0,
                  origin0, Ia, Q, OMEGA, QDOT, DOMEGA):
    nb, B, n = parent.shape[0], Q.shape[0], Q.shape[1]
    buf = np.zeros(_scratch_size(nb, n + 3))
    ws = _views(buf, nb, n + 3)
    q_ddot = np.empty((B, n))
    tau_m = np.empty((B, n))
    tau_des = np.empty((B, 3))
    measure = np.empty(B)
    for k in range(B):
        measure[k] = _render_state(parent, motor, ratio, mass, mtot, active, has_inertia, com0,
                                   inertia0, axis0, origin0, Ia, Q[k], OMEGA[k], QDOT[k], DOMEGA[k],
                                   ws, q_ddot[k], tau_m[k], tau_des[k])
    return q_ddot, tau_m, tau_des, measure


@njit(**_JIT)
def _inverse_dynamics_batch(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0,
                            axis0, origin0, Q, OMEGA, QDOT, DOMEGA, QDDOT):
    nb, B, n = parent.shape[0], Q.shape[0], Q.shape[1]
    buf = np.zeros(_scratch_size(nb, n + 3))
    R, inertia, Js, v3, ms, M, P, b, zero, m33, lam = _views(buf, nb, n + 3)
    t, com, axis, origin, w, dw, ao, ac, F, Nm = (v3[0], v3[1], v3[2], v3[3], v3[4], v3[5], v3[6],
                                                  v3[7], v3[8], v3[9])
    tau = np.empty((B, n + 3))
    for k in range(B):
        _kinematics(parent, motor, ratio, has_inertia, com0, inertia0, axis0, origin0, Q[k],
                    R, t, com, axis, origin, inertia, m33[0], m33[1])
        _newton_euler(parent, motor, ratio, mass, mtot, active, com, axis, origin, inertia,
                      OMEGA[k], QDOT[k], DOMEGA[k], QDDOT[k], w, dw, ao, ac, F, Nm, tau[k])
    return tau


# --------------------------------------------------------------------------------------------------
# Python API


class FastRenderer:
    """The rendering law (eq. 7-8, then 6) of one device and one rendered inertia, compiled.

    ``tree`` is any :class:`RigidBodyTree`; ``inertia_a`` the 3x3 inertia to render (frame
    coordinates); ``threshold`` the singularity threshold on ``sigma_min/sigma_max`` of M12 (``None``
    disables the check: the measure is returned and the accelerations may be non-finite). Results
    agree with :func:`igen_cli.model.rendering.render` to rounding.
    """

    def __init__(self, tree: RigidBodyTree, inertia_a,
                 threshold: float | None = DEFAULT_SINGULARITY_THRESHOLD):
        Ia = np.array(inertia_a, dtype=np.float64)
        if Ia.shape != (3, 3):
            raise ValueError(f"inertia_a: expected a 3x3 matrix, got shape {Ia.shape}")
        self.tree = tree
        self.inertia_a = Ia
        self.threshold = None if threshold is None else float(threshold)
        self.n = tree.n_motors
        self.nb = len(tree.bodies)
        c = np.ascontiguousarray
        mass = c(tree.mass, dtype=np.float64)
        inertia0 = c(tree.inertia0, dtype=np.float64)
        has_inertia = c(np.any(inertia0.reshape(self.nb, 9) != 0.0, axis=1), dtype=np.bool_)
        # the frame has no motor (index -1): 0 keeps indexing in range; it is never read
        motor = c(np.maximum(tree.motor_index, 0), dtype=np.int64)
        self._tree_args = (
            c(tree.parent, dtype=np.int64), motor, c(tree.ratio, dtype=np.float64), mass,
            float(mass.sum()), c((mass != 0.0) | has_inertia, dtype=np.bool_), has_inertia,
            c(tree.com0, dtype=np.float64), inertia0, c(tree.axis0, dtype=np.float64),
            c(tree.origin0, dtype=np.float64),
        )
        self._buf = np.zeros(_scratch_size(self.nb, self.n + 3))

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
            raise ValueError(f"render_one: expected q, q_dot of shape ({n},) and omega_B, domega_B of "
                             f"shape (3,), got {q.shape}, {q_dot.shape}, {omega_B.shape}, {domega_B.shape}")
        out = _render_one(*self._tree_args, self.inertia_a, q, omega_B, q_dot, domega_B, self._buf)
        threshold = self.threshold
        if threshold is not None and not out[3] >= threshold:
            check_measure(out[3], threshold, q)
        return out

    def render_batch(self, q, omega_B, q_dot, domega_B):
        """:meth:`render_one` over a batch: ``q (B, n), omega_B (B, 3), q_dot (B, n),
        domega_B (B, 3)`` (any common leading shape) -> results with that leading shape.

        Raises :class:`~igen_cli.errors.SingularityError` naming the first state below threshold."""
        n = self.n
        lead, (Q, W, QD, DW) = _stack("render_batch", (q, n, "q"), (omega_B, 3, "omega_B"),
                                      (q_dot, n, "q_dot"), (domega_B, 3, "domega_B"))
        q_ddot, tau_m, tau_des, measure = _render_batch(*self._tree_args, self.inertia_a, Q, W, QD, DW)
        if self.threshold is not None:
            check_measure(measure, self.threshold, Q)
        return (q_ddot.reshape(lead + (n,)), tau_m.reshape(lead + (n,)), tau_des.reshape(lead + (3,)),
                measure.reshape(lead))

    def inverse_dynamics_batch(self, q, omega_B, q_dot, domega_B, q_ddot):
        """Eq. (5) and (6) for a batch: ``tau (..., 3 + n) = [tau_a, tau_m]``, as
        :func:`igen_cli.model.dynamics.inverse_dynamics` (independent of ``inertia_a``)."""
        n = self.n
        lead, (Q, W, QD, DW, QDD) = _stack(
            "inverse_dynamics_batch", (q, n, "q"), (omega_B, 3, "omega_B"), (q_dot, n, "q_dot"),
            (domega_B, 3, "domega_B"), (q_ddot, n, "q_ddot"))
        tau = _inverse_dynamics_batch(*self._tree_args, Q, W, QD, DW, QDD)
        return tau.reshape(lead + (n + 3,))

    def warmup(self):
        """Compile (or load from the cache) every kernel now; returns ``self``."""
        z, z3 = np.zeros(self.n), np.zeros(3)
        _render_one(*self._tree_args, self.inertia_a, z, z3, z, z3, self._buf)
        _render_batch(*self._tree_args, self.inertia_a, z[None], z3[None], z[None], z3[None])
        _inverse_dynamics_batch(*self._tree_args, z[None], z3[None], z[None], z3[None], z[None])
        return self


def _stack(name, *arrays):
    """C-contiguous float64 ``(B, k)`` views of ``(..., k)`` arrays sharing one leading shape."""
    out = []
    lead = None
    for x, k, what in arrays:
        a = np.ascontiguousarray(x, dtype=np.float64)
        if a.ndim < 1 or a.shape[-1] != k:
            raise ValueError(f"{name}: {what} must have shape (..., {k}), got {a.shape}")
        if lead is None:
            lead = a.shape[:-1]
        elif a.shape[:-1] != lead:
            raise ValueError(f"{name}: {what} has leading shape {a.shape[:-1]}, expected {lead}")
        out.append(a.reshape(-1, k))
    return lead, out
