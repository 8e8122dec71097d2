"""The compiled kernels: every ``@njit`` function of the compiled backend, in one module.

Per-state kernels (:func:`_kinematics`, :func:`_mass_matrix` by composite inertias,
:func:`_newton_euler`, the rendering law :func:`_law` with its :func:`_measure`, the
:func:`_cholesky_solve`), the row loops over a batch and the one-state entry points. The math is
described in :mod:`igen_cli.model.compiled`; the numpy reference it is held to is
:mod:`igen_cli.model.dynamics` and :mod:`igen_cli.model.rendering`.

Why one module: numba's on-disk cache (``cache=True``) is invalidated only when the *defining*
file changes, and a cached caller embeds its callees' machine code, so the row loops and the
per-state kernels were kept in one file. (:mod:`igen_cli.model.jitcache` now keys every igen kernel
on all kernel sources, which covers the callers in other rings too.) Every compiled function lives here; the Python-side packing is
:mod:`.layout`, the classes :mod:`.renderer` and :mod:`.forward`.

The functions are written undecorated and compiled at the end of the module
(``name = njit(**_JIT)(name)``): the same machine code as with ``@njit``, but a mutation tool that
skips decorated functions (mutmut) can then mutate them, running them as Python under
``NUMBA_DISABLE_JIT=1`` (``benchmarks/mutation_model.sh``).
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.core import config as _numba_config
from numba.core.extending import intrinsic

from ..jitcache import njit

_JIT = dict(cache=True, error_model="numpy", nogil=True, fastmath={"contract", "reassoc", "nsz", "arcp"})
# fastmath without "nnan"/"ninf": non-finite results at a singularity must stay non-finite.
_JIT_NO_NRT = dict(_JIT, _nrt=False)
# Kernels that allocate nothing and return no array are compiled without numba's reference-counted
# memory (NRT): a compiled function that calls others increfs and decrefs every array argument and
# every view it makes (an atomic NRT call each, ~5-10 ns), and a profile of the compiled bench tick
# found those calls at about half of its time. Such a kernel may call NRT kernels (they keep their
# counts balanced) but must never receive an array from one (it would never be released).

# Layout: per-body quantities live in flat float arrays, body i's 3-vector at [3i:3i+3] and its 3x3
# matrix row-major at [9i:9i+9]; the N x N mass matrix row-major. Flat indexing keeps the per-state
# code free of stride arithmetic (about 20% faster than 2-D/3-D views, measured). State arrays are
# C-contiguous float64 (B, k), one row a state.


# --------------------------------------------------------------------------------------------------
# scratch: one float buffer carved into views (nothing is allocated per state)


def _scratch_size(nb, N):
    """Floats of scratch for ``nb`` bodies and ``N = 3 + n`` generalized speeds."""
    return 3 * 9 * nb + 14 * 3 * nb + nb + N * N + 3 * N + N


def _views(buf, nb, N):
    o = 0
    R = buf[o:o + 9 * nb]
    o += 9 * nb
    inertia = buf[o:o + 9 * nb]            # about each centre of mass
    o += 9 * nb
    Js = buf[o:o + 9 * nb]                 # composite (subtree) inertia about the frame origin
    o += 9 * nb
    t = buf[o:o + 3 * nb]
    o += 3 * nb
    com = buf[o:o + 3 * nb]
    o += 3 * nb
    axis = buf[o:o + 3 * nb]
    o += 3 * nb
    origin = buf[o:o + 3 * nb]
    o += 3 * nb
    hs = buf[o:o + 3 * nb]                 # composite first moment
    o += 3 * nb
    v0 = buf[o:o + 3 * nb]
    o += 3 * nb
    L = buf[o:o + 3 * nb]
    o += 3 * nb
    H = buf[o:o + 3 * nb]
    o += 3 * nb
    w = buf[o:o + 3 * nb]
    o += 3 * nb
    dw = buf[o:o + 3 * nb]
    o += 3 * nb
    ao = buf[o:o + 3 * nb]
    o += 3 * nb
    ac = buf[o:o + 3 * nb]
    o += 3 * nb
    F = buf[o:o + 3 * nb]
    o += 3 * nb
    Nm = buf[o:o + 3 * nb]
    o += 3 * nb
    ms = buf[o:o + nb]                     # composite mass
    o += nb
    M = buf[o:o + N * N]
    o += N * N
    P = buf[o:o + 3 * N]
    o += 3 * N
    b = buf[o:o + N].reshape((1, N))       # velocity terms
    return R, inertia, Js, t, com, axis, origin, hs, v0, L, H, w, dw, ao, ac, F, Nm, ms, M, P, b


# --------------------------------------------------------------------------------------------------
# model kernels, one state each


def _kinematics(ti, tf, Q, row, buf, nb):
    """``dynamics.kinematics`` at the state ``Q[row]``.

    A balanced rotor (``ti[4]``, :func:`igen_cli.model.compiled.layout.rotor_kinds`) takes its centre
    of mass and inertia through its parent's pose (its own angle does not change them), copies them
    on the frame and forms no pose of its own without children: the flywheels' six rings cost
    copies, a gimbal's wheel one rotation product instead of two.

    From the packed tree ``ti, tf`` (:func:`igen_cli.model.compiled.layout.pack`) into the scratch
    ``buf`` (the layout of :func:`_views`), both read by offsets: no array views, each of which
    costs an NRT reference-count pair (~15 ns) per call."""
    tC0, tI0, tA0, tO0 = 2 * nb, 5 * nb, 14 * nb, 17 * nb     # the packed tree's blocks (layout.pack)
    oR, oIn, oJs, oT, oC, oA, oO = 0, 9 * nb, 18 * nb, 27 * nb, 30 * nb, 33 * nb, 36 * nb   # _views' layout
    oHs, oV0, oL, oH, oW, oDw, oAo = 39 * nb, 42 * nb, 45 * nb, 48 * nb, 51 * nb, 54 * nb, 57 * nb
    oAc, oF, oNm, oMs, oM = 60 * nb, 63 * nb, 66 * nb, 69 * nb, 70 * nb
    for a in range(9):
        buf[oR + a] = 0.0
        buf[oIn + a] = tf[tI0 + a]
    buf[oR] = 1.0
    buf[oR + 4] = 1.0
    buf[oR + 8] = 1.0
    for a in range(3):
        buf[oT + a] = 0.0
        buf[oA + a] = 0.0
        buf[oO + a] = 0.0
        buf[oC + a] = tf[tC0 + a]
    for i in range(1, nb):
        p = ti[0, i]
        kind = ti[4, i]                 # layout.rotor_kinds: 0 generic, 1 rotor, 2 rotor without children
        i3, i9, p3, p9 = 3 * i, 9 * i, 3 * p, 9 * p
        x, y, z = tf[tA0 + i3], tf[tA0 + i3 + 1], tf[tA0 + i3 + 2]
        o0, o1, o2 = tf[tO0 + i3], tf[tO0 + i3 + 1], tf[tO0 + i3 + 2]
        if kind != 2:                   # the body's pose R, t (a leaf rotor's is read by nobody)
            s = tf[i] * Q[row, ti[1, i]]
            sn = np.sin(s)
            cc = 1.0 - np.cos(s)
            n2 = x * x + y * y + z * z
            # Rodrigues as the reference writes it: I + sin K + (1 - cos) K K, with K K = a a^T - |a|^2 I
            e00 = 1.0 + cc * (x * x - n2)
            e11 = 1.0 + cc * (y * y - n2)
            e22 = 1.0 + cc * (z * z - n2)
            e01 = -sn * z + cc * x * y
            e10 = sn * z + cc * x * y
            e02 = sn * y + cc * x * z
            e20 = -sn * y + cc * x * z
            e12 = -sn * x + cc * y * z
            e21 = sn * x + cc * y * z
            d0 = o0 - (e00 * o0 + e01 * o1 + e02 * o2)
            d1 = o1 - (e10 * o0 + e11 * o1 + e12 * o2)
            d2 = o2 - (e20 * o0 + e21 * o1 + e22 * o2)
            for a in range(3):
                r0, r1, r2 = buf[oR + p9 + 3 * a], buf[oR + p9 + 3 * a + 1], buf[oR + p9 + 3 * a + 2]
                buf[oR + i9 + 3 * a] = r0 * e00 + r1 * e10 + r2 * e20
                buf[oR + i9 + 3 * a + 1] = r0 * e01 + r1 * e11 + r2 * e21
                buf[oR + i9 + 3 * a + 2] = r0 * e02 + r1 * e12 + r2 * e22
                buf[oT + i3 + a] = r0 * d0 + r1 * d1 + r2 * d2 + buf[oT + p3 + a]
        if kind != 0 and p == 0:        # a rotor on the frame (pose 1, 0): its packed data as they are
            for a in range(3):
                buf[oA + i3 + a] = tf[tA0 + i3 + a]
                buf[oO + i3 + a] = tf[tO0 + i3 + a]
                buf[oC + i3 + a] = tf[tC0 + i3 + a]
            for a in range(9):
                buf[oIn + i9 + a] = tf[tI0 + i9 + a] if ti[3, i] else 0.0
            continue
        for a in range(3):
            r0, r1, r2 = buf[oR + p9 + 3 * a], buf[oR + p9 + 3 * a + 1], buf[oR + p9 + 3 * a + 2]
            buf[oA + i3 + a] = r0 * x + r1 * y + r2 * z
            buf[oO + i3 + a] = r0 * o0 + r1 * o1 + r2 * o2 + buf[oT + p3 + a]
        # centre of mass and inertia through the body's pose, a rotor's through its parent's
        b9, b3 = (i9, i3) if kind == 0 else (p9, p3)
        c0, c1, c2 = tf[tC0 + i3], tf[tC0 + i3 + 1], tf[tC0 + i3 + 2]
        for a in range(3):
            buf[oC + i3 + a] = (buf[oR + b9 + 3 * a] * c0 + buf[oR + b9 + 3 * a + 1] * c1
                                + buf[oR + b9 + 3 * a + 2] * c2 + buf[oT + b3 + a])
        if ti[3, i]:
            for a in range(3):       # inertia = R I0 R^T
                r0, r1, r2 = buf[oR + b9 + 3 * a], buf[oR + b9 + 3 * a + 1], buf[oR + b9 + 3 * a + 2]
                q0 = r0 * tf[tI0 + i9] + r1 * tf[tI0 + i9 + 3] + r2 * tf[tI0 + i9 + 6]
                q1 = r0 * tf[tI0 + i9 + 1] + r1 * tf[tI0 + i9 + 4] + r2 * tf[tI0 + i9 + 7]
                q2 = r0 * tf[tI0 + i9 + 2] + r1 * tf[tI0 + i9 + 5] + r2 * tf[tI0 + i9 + 8]
                for c in range(a, 3):
                    v = q0 * buf[oR + b9 + 3 * c] + q1 * buf[oR + b9 + 3 * c + 1] + q2 * buf[oR + b9 + 3 * c + 2]
                    buf[oIn + i9 + 3 * a + c] = v
                    buf[oIn + i9 + 3 * c + a] = v
        else:
            for a in range(9):
                buf[oIn + i9 + a] = 0.0


def _mass_matrix(ti, tf, buf, N, nb):
    """``dynamics.mass_matrix`` for one state: the Jacobian sum grouped by subtree (or the packed
    constant matrix of a tree of rotors on the frame, ``layout.CONSTANT_M``).

    From the packed tree ``ti, tf`` (:func:`igen_cli.model.compiled.layout.pack`) into the scratch
    ``buf`` (the layout of :func:`_views`), both read by offsets: no array views, each of which
    costs an NRT reference-count pair (~15 ns) per call."""
    oR, oIn, oJs, oT, oC, oA, oO = 0, 9 * nb, 18 * nb, 27 * nb, 30 * nb, 33 * nb, 36 * nb   # _views' layout
    oHs, oV0, oL, oH, oW, oDw, oAo = 39 * nb, 42 * nb, 45 * nb, 48 * nb, 51 * nb, 54 * nb, 57 * nb
    oAc, oF, oNm, oMs, oM = 60 * nb, 63 * nb, 66 * nb, 69 * nb, 70 * nb
    oP = oM + N * N
    if ti[4, 0]:                  # layout.CONSTANT_M: every body a rotor on the frame, M packed once
        o = 20 * nb + 14
        for a in range(N * N):
            buf[oM + a] = tf[o + a]
        return
    # own mass, first moment and inertia about the frame origin of every body ...
    for i in range(nb):
        i3, i9 = 3 * i, 9 * i
        m = tf[nb + i]
        cx, cy, cz = buf[oC + i3], buf[oC + i3 + 1], buf[oC + i3 + 2]
        buf[oMs + i] = m
        buf[oHs + i3], buf[oHs + i3 + 1], buf[oHs + i3 + 2] = m * cx, m * cy, m * cz
        c2 = cx * cx + cy * cy + cz * cz
        buf[oJs + i9] = buf[oIn + i9] + m * (c2 - cx * cx)
        buf[oJs + i9 + 4] = buf[oIn + i9 + 4] + m * (c2 - cy * cy)
        buf[oJs + i9 + 8] = buf[oIn + i9 + 8] + m * (c2 - cz * cz)
        v = buf[oIn + i9 + 1] - m * cx * cy
        buf[oJs + i9 + 1], buf[oJs + i9 + 3] = v, v
        v = buf[oIn + i9 + 2] - m * cx * cz
        buf[oJs + i9 + 2], buf[oJs + i9 + 6] = v, v
        v = buf[oIn + i9 + 5] - m * cy * cz
        buf[oJs + i9 + 5], buf[oJs + i9 + 7] = v, v
    # ... summed over subtrees (a child comes after its parent)
    for i in range(nb - 1, 0, -1):
        p = ti[0, i]
        buf[oMs + p] += buf[oMs + i]
        for a in range(3):
            buf[oHs + 3 * p + a] += buf[oHs + 3 * i + a]
        for a in range(9):
            buf[oJs + 9 * p + a] += buf[oJs + 9 * i + a]
    # momentum of each joint's subtree for a unit joint rate (velocity field v(x) = v0 + a x x,
    # v0 = o x a): linear L = m v0 + a x h, angular about the origin H = J a + h x v0
    for j in range(1, nb):
        j3, j9 = 3 * j, 9 * j
        ax, ay, az = buf[oA + j3], buf[oA + j3 + 1], buf[oA + j3 + 2]
        ox, oy, oz = buf[oO + j3], buf[oO + j3 + 1], buf[oO + j3 + 2]
        vx, vy, vz = oy * az - oz * ay, oz * ax - ox * az, ox * ay - oy * ax
        buf[oV0 + j3], buf[oV0 + j3 + 1], buf[oV0 + j3 + 2] = vx, vy, vz
        m = buf[oMs + j]
        hx, hy, hz = buf[oHs + j3], buf[oHs + j3 + 1], buf[oHs + j3 + 2]
        buf[oL + j3] = m * vx + (ay * hz - az * hy)
        buf[oL + j3 + 1] = m * vy + (az * hx - ax * hz)
        buf[oL + j3 + 2] = m * vz + (ax * hy - ay * hx)
        buf[oH + j3] = buf[oJs + j9] * ax + buf[oJs + j9 + 1] * ay + buf[oJs + j9 + 2] * az + (hy * vz - hz * vy)
        buf[oH + j3 + 1] = (buf[oJs + j9 + 3] * ax + buf[oJs + j9 + 4] * ay + buf[oJs + j9 + 5] * az
                            + (hz * vx - hx * vz))
        buf[oH + j3 + 2] = (buf[oJs + j9 + 6] * ax + buf[oJs + j9 + 7] * ay + buf[oJs + j9 + 8] * az
                            + (hx * vy - hy * vx))
    for a in range(N * N):
        buf[oM + a] = 0.0
    # frame columns: the twists e_k through the origin, whose subtree is the whole device;
    # P (column c at [3c:3c+3]) is each column's linear momentum, e_k x h here
    hx, hy, hz = buf[oHs + 0], buf[oHs + 1], buf[oHs + 2]
    for a in range(3):
        for c in range(3):
            buf[oM + a * N + c] = buf[oJs + 3 * a + c]
    buf[oP + 0], buf[oP + 1], buf[oP + 2] = 0.0, -hz, hy
    buf[oP + 3], buf[oP + 4], buf[oP + 5] = hz, 0.0, -hx
    buf[oP + 6], buf[oP + 7], buf[oP + 8] = -hy, hx, 0.0
    for a in range(9, 3 * N):
        buf[oP + a] = 0.0
    # joint columns, summed onto the motors through the coupling
    for j in range(1, nb):
        j3 = 3 * j
        cj = 3 + ti[1, j]
        rj = tf[j]
        Hx, Hy, Hz = buf[oH + j3], buf[oH + j3 + 1], buf[oH + j3 + 2]
        Lx, Ly, Lz = buf[oL + j3], buf[oL + j3 + 1], buf[oL + j3 + 2]
        buf[oM + cj] += rj * Hx
        buf[oM + N + cj] += rj * Hy
        buf[oM + 2 * N + cj] += rj * Hz
        buf[oP + 3 * cj] += rj * Lx
        buf[oP + 3 * cj + 1] += rj * Ly
        buf[oP + 3 * cj + 2] += rj * Lz
        i = j
        while i > 0:              # j's ancestors, j included
            i3 = 3 * i
            ci = 3 + ti[1, i]
            val = tf[i] * rj * (buf[oA + i3] * Hx + buf[oA + i3 + 1] * Hy + buf[oA + i3 + 2] * Hz
                                   + buf[oV0 + i3] * Lx + buf[oV0 + i3 + 1] * Ly + buf[oV0 + i3 + 2] * Lz)
            buf[oM + ci * N + cj] += val
            if i != j:
                buf[oM + cj * N + ci] += val
            i = ti[0, i]
    # translational energy about the system centre of mass: - P^T P / m
    mtot = tf[20 * nb + 9]        # a local: a store into buf may alias tf for the compiler (a reload each time)
    for i in range(N):
        px, py, pz = buf[oP + 3 * i], buf[oP + 3 * i + 1], buf[oP + 3 * i + 2]
        for c in range(i, N):
            v = (buf[oM + i * N + c]
                 - (px * buf[oP + 3 * c] + py * buf[oP + 3 * c + 1] + pz * buf[oP + 3 * c + 2]) / mtot)
            buf[oM + i * N + c] = v
            buf[oM + c * N + i] = v


def _newton_euler(ti, tf, buf, OMEGA, QDOT, DOMEGA, QDDOT, with_acc, row, TAU, kt, nb):
    """``dynamics.inverse_dynamics`` at state ``row`` of the arrays, into ``TAU[kt]``; with
    ``with_acc`` false the accelerations are taken as zero (the velocity terms).

    From the packed tree ``ti, tf`` (:func:`igen_cli.model.compiled.layout.pack`) into the scratch
    ``buf`` (the layout of :func:`_views`), both read by offsets: no array views, each of which
    costs an NRT reference-count pair (~15 ns) per call."""
    N = TAU.shape[1]
    oR, oIn, oJs, oT, oC, oA, oO = 0, 9 * nb, 18 * nb, 27 * nb, 30 * nb, 33 * nb, 36 * nb   # _views' layout
    oHs, oV0, oL, oH, oW, oDw, oAo = 39 * nb, 42 * nb, 45 * nb, 48 * nb, 51 * nb, 54 * nb, 57 * nb
    oAc, oF, oNm, oMs, oM = 60 * nb, 63 * nb, 66 * nb, 69 * nb, 70 * nb
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(nb):
        i3 = 3 * i
        if i == 0:
            for a in range(3):
                buf[oW + a] = OMEGA[row, a]
                buf[oDw + a] = DOMEGA[row, a] if with_acc else 0.0
                buf[oAo + a] = 0.0
        else:
            p3 = 3 * ti[0, i]
            rate = tf[i] * QDOT[row, ti[1, i]]
            acc = tf[i] * QDDOT[row, ti[1, i]] if with_acc else 0.0
            ax, ay, az = buf[oA + i3], buf[oA + i3 + 1], buf[oA + i3 + 2]
            wx, wy, wz = buf[oW + p3], buf[oW + p3 + 1], buf[oW + p3 + 2]
            buf[oW + i3] = wx + ax * rate
            buf[oW + i3 + 1] = wy + ay * rate
            buf[oW + i3 + 2] = wz + az * rate
            ex, ey, ez = buf[oDw + p3], buf[oDw + p3 + 1], buf[oDw + p3 + 2]
            buf[oDw + i3] = ex + (wy * az - wz * ay) * rate + ax * acc
            buf[oDw + i3 + 1] = ey + (wz * ax - wx * az) * rate + ay * acc
            buf[oDw + i3 + 2] = ez + (wx * ay - wy * ax) * rate + az * acc
            rx = buf[oO + i3] - buf[oO + p3]
            ry = buf[oO + i3 + 1] - buf[oO + p3 + 1]
            rz = buf[oO + i3 + 2] - buf[oO + p3 + 2]
            ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
            buf[oAo + i3] = buf[oAo + p3] + (ey * rz - ez * ry) + (wy * uz - wz * uy)
            buf[oAo + i3 + 1] = buf[oAo + p3 + 1] + (ez * rx - ex * rz) + (wz * ux - wx * uz)
            buf[oAo + i3 + 2] = buf[oAo + p3 + 2] + (ex * ry - ey * rx) + (wx * uy - wy * ux)
        m = tf[nb + i]
        if m != 0.0:
            wx, wy, wz = buf[oW + i3], buf[oW + i3 + 1], buf[oW + i3 + 2]
            ex, ey, ez = buf[oDw + i3], buf[oDw + i3 + 1], buf[oDw + i3 + 2]
            rx = buf[oC + i3] - buf[oO + i3]
            ry = buf[oC + i3 + 1] - buf[oO + i3 + 1]
            rz = buf[oC + i3 + 2] - buf[oO + i3 + 2]
            ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
            buf[oAc + i3] = buf[oAo + i3] + (ey * rz - ez * ry) + (wy * uz - wz * uy)
            buf[oAc + i3 + 1] = buf[oAo + i3 + 1] + (ez * rx - ex * rz) + (wz * ux - wx * uz)
            buf[oAc + i3 + 2] = buf[oAo + i3 + 2] + (ex * ry - ey * rx) + (wx * uy - wy * ux)
            s0 += m * buf[oAc + i3]
            s1 += m * buf[oAc + i3 + 1]
            s2 += m * buf[oAc + i3 + 2]
    # acceleration of the frame origin that keeps the system centre of mass fixed
    mtot = tf[20 * nb + 9]
    g0, g1, g2 = -s0 / mtot, -s1 / mtot, -s2 / mtot
    # d'Alembert wrench of each body about the frame origin: force F, moment Nm
    for i in range(nb):
        i3, i9 = 3 * i, 9 * i
        if not ti[2, i]:
            for a in range(3):
                buf[oF + i3 + a] = 0.0
                buf[oNm + i3 + a] = 0.0
            continue
        m = tf[nb + i]
        f0, f1, f2 = 0.0, 0.0, 0.0
        if m != 0.0:
            f0, f1, f2 = m * (buf[oAc + i3] + g0), m * (buf[oAc + i3 + 1] + g1), m * (buf[oAc + i3 + 2] + g2)
        wx, wy, wz = buf[oW + i3], buf[oW + i3 + 1], buf[oW + i3 + 2]
        ex, ey, ez = buf[oDw + i3], buf[oDw + i3 + 1], buf[oDw + i3 + 2]
        I0, I1, I2, I3, I4, I5, I6, I7, I8 = (buf[oIn + i9], buf[oIn + i9 + 1], buf[oIn + i9 + 2], buf[oIn + i9 + 3],
                                              buf[oIn + i9 + 4], buf[oIn + i9 + 5], buf[oIn + i9 + 6],
                                              buf[oIn + i9 + 7], buf[oIn + i9 + 8])
        h0 = I0 * wx + I1 * wy + I2 * wz
        h1 = I3 * wx + I4 * wy + I5 * wz
        h2 = I6 * wx + I7 * wy + I8 * wz
        cx, cy, cz = buf[oC + i3], buf[oC + i3 + 1], buf[oC + i3 + 2]
        buf[oF + i3], buf[oF + i3 + 1], buf[oF + i3 + 2] = f0, f1, f2
        buf[oNm + i3] = I0 * ex + I1 * ey + I2 * ez + (wy * h2 - wz * h1) + (cy * f2 - cz * f1)
        buf[oNm + i3 + 1] = I3 * ex + I4 * ey + I5 * ez + (wz * h0 - wx * h2) + (cz * f0 - cx * f2)
        buf[oNm + i3 + 2] = I6 * ex + I7 * ey + I8 * ez + (wx * h1 - wy * h0) + (cx * f1 - cy * f0)
    # projection on the partial velocities: subtree wrench sums, leaves to root; a joint's
    # generalized force is its axis . (subtree moment about its origin)
    for c in range(3, N):
        TAU[kt, c] = 0.0
    for i in range(nb - 1, 0, -1):
        i3, p3 = 3 * i, 3 * ti[0, i]
        ax, ay, az = buf[oA + i3], buf[oA + i3 + 1], buf[oA + i3 + 2]
        ox, oy, oz = buf[oO + i3], buf[oO + i3 + 1], buf[oO + i3 + 2]
        fx, fy, fz = buf[oF + i3], buf[oF + i3 + 1], buf[oF + i3 + 2]
        nx, ny, nz = buf[oNm + i3], buf[oNm + i3 + 1], buf[oNm + i3 + 2]
        TAU[kt, 3 + ti[1, i]] += tf[i] * (ax * (nx - (oy * fz - oz * fy)) + ay * (ny - (oz * fx - ox * fz))
                                             + az * (nz - (ox * fy - oy * fx)))
        buf[oF + p3] += fx
        buf[oF + p3 + 1] += fy
        buf[oF + p3 + 2] += fz
        buf[oNm + p3] += nx
        buf[oNm + p3 + 1] += ny
        buf[oNm + p3 + 2] += nz
    TAU[kt, 0], TAU[kt, 1], TAU[kt, 2] = buf[oNm + 0], buf[oNm + 1], buf[oNm + 2]


def _sqrt(x):
    """``np.sqrt(x)`` (NaN below zero): the Python form, under ``NUMBA_DISABLE_JIT``."""
    return np.sqrt(x)


if not _numba_config.DISABLE_JIT:
    @intrinsic
    def _sqrt(typingctx, x):      # noqa: F811 - the compiled form of the function above
        """LLVM's ``llvm.sqrt.f64`` (IEEE square root, NaN below zero): unlike numba's ``np.sqrt``,
        a call to libm's ``sqrt`` that may set ``errno``, the loop vectoriser can widen it."""
        if not isinstance(x, types.Float):
            return None

        def codegen(context, builder, signature, args):
            fn = builder.module.declare_intrinsic("llvm.sqrt", [args[0].type])
            return builder.call(fn, args)
        return types.float64(types.float64), codegen


_CUBIC_ROOT_FIT = (0.8660618516444856, 0.16540433642362945, -0.040881229047715906, 0.009443616950108688)
"""Coefficients (in powers of ``s``) of a cubic within 3.7e-5 of ``cos(arccos(s) / 3)`` on ``[0, 1]``
(a Chebyshev fit), the start of :func:`_measure`'s two Newton steps."""


def _measure(a00, a01, a02, a11, a12, a22):
    """``sqrt(lambda_min / lambda_max)`` of the symmetric positive semi-definite 3x3 matrix
    ``[[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]`` (negative eigenvalues count as zero),
    as ``rendering.gram_inverse`` computes it with ``eigh``.

    Closed form, accurate to rounding times the matrix norm (as LAPACK) also for repeated
    eigenvalues: the eigenvalue farthest from the other two by the trigonometric formula (where
    that formula is well conditioned), its eigenvector by a cross product of two rows of
    ``A - lambda I``, then the other two from the 2x2 restriction of ``A`` to its complement.

    The trigonometric formula's ``cos(arccos(r) / 3)`` (``cos(arccos(r) / 3 + 2 pi / 3)`` for
    ``r < 0``, which is ``-cos(arccos(-r) / 3)``) is the largest root ``c`` of ``4 c^3 - 3 c = |r|``:
    two Newton steps from a fitted cubic (:data:`_CUBIC_ROOT_FIT`; the root is simple, the slope
    6-9, so the steps square the fit's 3.7e-5 to below rounding). No libm call and no branch (every
    choice a select): the loop over states (:func:`_packed_measures`) vectorises, ~4x cheaper a
    state than ``arccos`` and ``cos``, the same results to a few ulp."""
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)
    flat = p2 == 0.0                                 # a multiple of the identity: answered at the end
    p = _sqrt((6.0 if flat else p2) / 6.0)
    ip = 1.0 / p
    c00, c11, c22, c01, c02, c12 = b00 * ip, b11 * ip, b22 * ip, a01 * ip, a02 * ip, a12 * ip
    r = 0.5 * (c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02) + c02 * (c01 * c12 - c11 * c02))
    r = min(1.0, max(-1.0, r))
    ra = abs(r)
    c = _CUBIC_ROOT_FIT[0] + ra * (_CUBIC_ROOT_FIT[1] + ra * (_CUBIC_ROOT_FIT[2] + ra * _CUBIC_ROOT_FIT[3]))
    c = c - (4.0 * c * c * c - 3.0 * c - ra) / (12.0 * c * c - 3.0)
    c = c - (4.0 * c * c * c - 3.0 * c - ra) / (12.0 * c * c - 3.0)
    # r >= 0: the largest is the farthest (minus q); r < 0: the smallest is
    l1 = 2.0 * p * c if r >= 0.0 else -2.0 * p * c
    # its eigenvector e: the longest cross product of two rows of A - (q + l1) I (rank 2)
    d0, d1, d2 = b00 - l1, b11 - l1, b22 - l1
    x0, x1, x2 = a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01
    y0, y1, y2 = a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02
    z0, z1, z2 = d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02
    nx, ny, nz = x0 * x0 + x1 * x1 + x2 * x2, y0 * y0 + y1 * y1 + y2 * y2, z0 * z0 + z1 * z1 + z2 * z2
    use_x = nx >= ny and nx >= nz
    use_y = ny >= nz
    e0 = x0 if use_x else (y0 if use_y else z0)
    e1 = x1 if use_x else (y1 if use_y else z1)
    e2 = x2 if use_x else (y2 if use_y else z2)
    ne = nx if use_x else (ny if use_y else nz)
    # unit v along e, and an orthonormal basis (u, w) of its complement
    s = 1.0 / _sqrt(ne)
    v0, v1, v2 = e0 * s, e1 * s, e2 * s
    big0 = abs(e0) > abs(e1)
    s = 1.0 / _sqrt((e0 * e0 if big0 else e1 * e1) + e2 * e2)
    u0 = -e2 * s if big0 else 0.0
    u1 = 0.0 if big0 else e2 * s
    u2 = e0 * s if big0 else -e1 * s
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
    # the first eigenvalue as a Rayleigh quotient; the 2x2 block's as a Jacobi rotation gives them
    lv = (v0 * (a00 * v0 + a01 * v1 + a02 * v2) + v1 * (a01 * v0 + a11 * v1 + a12 * v2)
          + v2 * (a02 * v0 + a12 * v1 + a22 * v2))
    dlt = 0.5 * (s00 - s11)
    den = abs(dlt) + _sqrt(dlt * dlt + s01 * s01)
    corr = s01 * s01 / (den if den > 0.0 else 1.0) if den > 0.0 else 0.0
    hi = s00 + corr if dlt >= 0.0 else s11 + corr
    lo = s11 - corr if dlt >= 0.0 else s00 - corr
    lmax = max(lv, hi, 0.0)
    lmin = max(min(lv, lo), 0.0)
    res = _sqrt(lmin / (lmax if lmax > 0.0 else 1.0))
    return (1.0 if q > 0.0 else 0.0) if flat else res


def _measures_of_columns(G, stride, count, MEASURE, k0):
    """``MEASURE[k0 + k] = sigma_min / sigma_max`` of M12 from the Gram entries ``G[k + j stride]``
    (``j = 0..5``: ``g00, g01, g02, g11, g12, g22``) for ``k < count``: the Gram rows of a block of
    states stored as columns (structure of arrays), so that the loop over the states vectorises
    (:func:`_measure` inlined: no call, no branch, no libm; DGG ~0.07 -> ~0.01 us a state; the
    same loop over ``(B, 6)`` rows, :func:`_packed_measures`, does not gain). The specialised
    kernels' measure (:mod:`.specialise`)."""
    for k in range(count):
        MEASURE[k0 + k] = _measure_inline(G[k], G[stride + k], G[2 * stride + k], G[3 * stride + k],
                                          G[4 * stride + k], G[5 * stride + k])


def _gram(M, N):
    """The upper triangle ``g00, g01, g02, g11, g12, g22`` of ``M12 M12^T`` from the flat ``N x N``
    mass matrix ``M`` (the law's Gram matrix, and the measure's)."""
    g00 = 0.0
    g01 = 0.0
    g02 = 0.0
    g11 = 0.0
    g12 = 0.0
    g22 = 0.0
    for j in range(3, N):
        m0, m1, m2 = M[j], M[N + j], M[2 * N + j]
        g00 += m0 * m0
        g01 += m0 * m1
        g02 += m0 * m2
        g11 += m1 * m1
        g12 += m1 * m2
        g22 += m2 * m2
    return g00, g01, g02, g11, g12, g22


def _measure_of(M, N):
    """``sigma_min / sigma_max`` of the ``M12`` block of the flat ``N x N`` mass matrix ``M``."""
    g00, g01, g02, g11, g12, g22 = _gram(M, N)
    return _measure(g00, g01, g02, g11, g12, g22)


def _ldl3_solve(g00, g01, g02, g11, g12, g22, r0, r1, r2):
    """``G^-1 r`` for the symmetric 3x3 ``G`` (upper triangle) by LDL^T; NaN when not positive definite."""
    d0 = g00
    l10, l20 = g01 / d0, g02 / d0
    d1 = g11 - l10 * g01
    l21 = (g12 - l20 * g01) / d1
    d2 = g22 - l20 * g02 - l21 * l21 * d1
    if d0 > 0.0 and d1 > 0.0 and d2 > 0.0:
        z1 = r1 - l10 * r0
        y2 = (r2 - l20 * r0 - l21 * z1) / d2
        y1 = z1 / d1 - l21 * y2
        y0 = r0 / d0 - l10 * y1 - l20 * y2
        return y0, y1, y2
    return np.nan, np.nan, np.nan


def _sr_lambda2(sr, measure, trace):
    """``lambda^2`` of the singularity-robust inverse (``sr`` as :func:`_law`'s) at a state of this
    ``measure`` (sigma_min / sigma_max of M12) and Gram trace: ``(damping (1 - measure / threshold))^2
    trace`` below the threshold, else 0. One rule for the law and :func:`_add_frame_torque`."""
    x = 1.0 - measure / sr[0]
    if x > 0.0:
        x = min(x, 1.0)
        return sr[1] * sr[1] * trace * x * x
    return 0.0


def _law(M, b, Ia, sr, OMEGA, DOMEGA, QDOT, GRAD, row, Q_DDOT, TAU_M, TAU_DES, GRAM):
    """Eq. (7), (8) then (6) at state ``row`` from ``M`` and the velocity terms ``b[0]``, into that
    row of the outputs; ``GRAM[row]`` gets the upper triangle of ``M12 M12^T`` for :func:`_measure`.

    ``sr = [sr_threshold, sr_damping, ns_gain, ns_damping]``: the singularity-robust inverse of
    :mod:`igen_cli.model.rendering` (``lambda^2`` added to the Gram matrix's diagonal below the
    threshold; ``sr_threshold = 0`` is the exact eq. 8 and costs one comparison), then the null-space
    motion ``(I - M12^+ M12) (ns_gain GRAD - ns_damping QDOT[row])`` of a redundant device (``GRAD``
    the measure's gradient, :func:`_render_rows`; overwritten with ``z``), with the exact
    (undamped) pseudo-inverse so that eq. 5's torque is unchanged."""
    N = b.shape[1]
    n = N - 3
    wx, wy, wz = OMEGA[row, 0], OMEGA[row, 1], OMEGA[row, 2]
    h0 = Ia[0, 0] * wx + Ia[0, 1] * wy + Ia[0, 2] * wz
    h1 = Ia[1, 0] * wx + Ia[1, 1] * wy + Ia[1, 2] * wz
    h2 = Ia[2, 0] * wx + Ia[2, 1] * wy + Ia[2, 2] * wz
    e0, e1, e2 = DOMEGA[row, 0], DOMEGA[row, 1], DOMEGA[row, 2]
    t0 = Ia[0, 0] * e0 + Ia[0, 1] * e1 + Ia[0, 2] * e2 + (wy * h2 - wz * h1)
    t1 = Ia[1, 0] * e0 + Ia[1, 1] * e1 + Ia[1, 2] * e2 + (wz * h0 - wx * h2)
    t2 = Ia[2, 0] * e0 + Ia[2, 1] * e1 + Ia[2, 2] * e2 + (wx * h1 - wy * h0)
    TAU_DES[row, 0], TAU_DES[row, 1], TAU_DES[row, 2] = t0, t1, t2
    rhs0 = t0 - (M[0] * e0 + M[1] * e1 + M[2] * e2) - b[0, 0]
    rhs1 = t1 - (M[N] * e0 + M[N + 1] * e1 + M[N + 2] * e2) - b[0, 1]
    rhs2 = t2 - (M[2 * N] * e0 + M[2 * N + 1] * e1 + M[2 * N + 2] * e2) - b[0, 2]
    g00, g01, g02, g11, g12, g22 = _gram(M, N)
    GRAM[row, 0], GRAM[row, 1], GRAM[row, 2] = g00, g01, g02
    GRAM[row, 3], GRAM[row, 4], GRAM[row, 5] = g11, g12, g22
    if sr[0] > 0.0:
        lam2 = _sr_lambda2(sr, _measure(g00, g01, g02, g11, g12, g22), g00 + g11 + g22)
        g00 += lam2
        g11 += lam2
        g22 += lam2
    # y = (M12 M12^T + lambda^2 I)^-1 rhs by LDL^T (the eigensolve of _measure is only for the measure); NaN
    # once a direction is lost, where rendering.gram_inverse gives non-finite values too
    y0, y1, y2 = _ldl3_solve(g00, g01, g02, g11, g12, g22, rhs0, rhs1, rhs2)
    # q_ddot = M12^T y (eq. 8), tau_m = M21 Omega_dot + M22 q_ddot + b_m (eq. 6)
    for i in range(n):
        Q_DDOT[row, i] = M[3 + i] * y0 + M[N + 3 + i] * y1 + M[2 * N + 3 + i] * y2
    ns_k, ns_d = sr[2], sr[3]
    if n > 3 and (ns_k > 0.0 or ns_d > 0.0):
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        for i in range(n):
            z = -ns_d * QDOT[row, i]
            if ns_k > 0.0:
                z += ns_k * GRAD[i]
            GRAD[i] = z
            u0 += M[3 + i] * z
            u1 += M[N + 3 + i] * z
            u2 += M[2 * N + 3 + i] * z
        p0, p1, p2 = _ldl3_solve(GRAM[row, 0], GRAM[row, 1], GRAM[row, 2], GRAM[row, 3], GRAM[row, 4],
                                 GRAM[row, 5], u0, u1, u2)
        for i in range(n):
            Q_DDOT[row, i] += GRAD[i] - (M[3 + i] * p0 + M[N + 3 + i] * p1 + M[2 * N + 3 + i] * p2)
    for i in range(n):
        r = (3 + i) * N
        v = M[r] * e0 + M[r + 1] * e1 + M[r + 2] * e2 + b[0, 3 + i]
        for j in range(n):
            v += M[r + 3 + j] * Q_DDOT[row, j]
        TAU_M[row, i] = v


# --------------------------------------------------------------------------------------------------
# row loops and entry points, each compiled for one signature. The per-state kernels read the packed
# tree ``ti, tf`` (layout.pack) and the scratch ``buf`` by offsets; the row loops and the one-state
# entry points take the two packed arrays (each argument of a call from Python costs time, each array
# view made inside a compiled call an NRT reference-count pair). The older entry points taking the 11
# "tree args" (parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0, origin0,
# views of the packed arrays; :func:`_unpack`) still work: they pack them again (:func:`_repack`).
# The one kernel meant for other compiled code is the public forward_rows (see FastDynamics.kernel);
# everything with a leading underscore is private to the compiled package.

def _sr(ti, tf):
    """The steering's ``[sr_threshold, sr_damping, ns_gain, ns_damping]``: the four floats after the
    total mass at the end of the packed ``tf`` (:func:`igen_cli.model.compiled.layout.pack`)."""
    nb = ti.shape[1]
    return tf[20 * nb + 10:20 * nb + 14]


def _unpack(ti, tf):
    """Tree args and the 3x3 ``Ia`` as views of the packed arrays (the layout of
    :func:`igen_cli.model.compiled.layout.pack`; change both together)."""
    nb = ti.shape[1]
    return (ti[0], ti[1], tf[0:nb], tf[nb:2 * nb], tf[20 * nb + 9], ti[2], ti[3], tf[2 * nb:5 * nb],
            tf[5 * nb:14 * nb], tf[14 * nb:17 * nb], tf[17 * nb:20 * nb],
            tf[20 * nb:20 * nb + 9].reshape((3, 3)))


def _repack(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0, origin0, Ia, sr):
    """The packed ``(ti, tf)`` of tree args (the inverse of :func:`_unpack`, with ``sr``): what the
    entry points taking tree args hand to the kernels."""
    nb = parent.shape[0]
    ti = np.empty((5, nb), dtype=np.int64)
    tf = np.empty(20 * nb + 14)
    for i in range(nb):
        ti[0, i], ti[1, i], ti[2, i], ti[3, i] = parent[i], motor[i], active[i], has_inertia[i]
        ti[4, i] = 0                           # every body generic (layout.rotor_kinds is the Python side's)
        tf[i], tf[nb + i] = ratio[i], mass[i]
    for a in range(3 * nb):
        tf[2 * nb + a], tf[14 * nb + a], tf[17 * nb + a] = com0[a], axis0[a], origin0[a]
    for a in range(9 * nb):
        tf[5 * nb + a] = inertia0[a]
    for a in range(3):
        for c in range(3):
            tf[20 * nb + 3 * a + c] = Ia[a, c]
    tf[20 * nb + 9] = mtot
    for a in range(4):                         # the steering (_sr): robust inverse, null space
        tf[20 * nb + 10 + a] = sr[a] if a < sr.shape[0] else 0.0
    return ti, tf


def _packed_rows(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, MEASURE, GRAM, GRAD):
    """The rendering law at every row of the state arrays, into the same rows of the outputs;
    ``GRAM (B, 6)`` and ``GRAD (n,)`` scratch (the caller allocates: this kernel is compiled without
    NRT, see ``_JIT_NO_NRT``): the row loop :func:`_law_loop` with the sizes at run time, then
    :func:`_packed_measures`.

    The entry of the compiled bench (``_render_one_into``) and, for a tree the generator of
    :mod:`.specialise` does not handle (or ``FastRenderer(..., specialise=False)``), of
    ``render_one`` and ``render_batch``; for the others, those two run the kernel generated from this
    loop for the tree (the same maths unrolled: to rounding, not bit for bit). The compiled
    integrator calls :func:`_packed_law_rows` (the same loop, specialised by size for the DGG)
    instead: specialising these entries by size too (each one inlines the loop, twice then) made
    ``render_batch`` B = 1000 0.59 -> 0.36 us a DGG state but the renderer group's cold compile
    12.1 -> 15.4 s CPU (``docs/performance.md``)."""
    _law_loop(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, GRAM, GRAD, Q.shape[1] + 3, ti.shape[1])
    _packed_measures(GRAM, MEASURE)


def _packed_measures(GRAM, MEASURE):
    """``MEASURE[k] = sigma_min / sigma_max`` of M12 from the Gram rows ``GRAM[k]`` that
    :func:`_law` left (the eigensolve of :func:`_measure`).

    A pass of its own: the states are independent, so the long dependency chain of each eigensolve
    overlaps with the next (about 60 ns a state saved against calling it inside the law loop). And
    apart from the law because it is the dearest part of one state (~0.15-0.2 us of ~0.65, DGG) and
    the law does not need it: the compiled integrator asks for it only at the one stage a step
    whose measure it reads (the singularity event) and where a right-hand side is not finite."""
    for k in range(GRAM.shape[0]):
        MEASURE[k] = _measure(GRAM[k, 0], GRAM[k, 1], GRAM[k, 2], GRAM[k, 3], GRAM[k, 4], GRAM[k, 5])


SPECIALISED_SIZES = ((6, 4),)
"""``(N = n + 3, nb)`` for which :func:`_packed_law_rows` runs its loop with both as compile-time
constants: the DGG's (``dgg``, ``dgg-tree``; the issue's sweep device). Each size is one more
branch of that kernel's specialised version (with the flywheels' (6, 7) and the prototype's (7, 5)
too, and in the renderer's entries, the renderer group's cold compile went from 12.1 to 30.0 s CPU),
so only the DGG's, and only in the integrator (``docs/performance.md``)."""


def _packed_law_rows(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, GRAM, GRAD, sized):
    """:func:`_packed_rows` without the measure: eq. (7), (8), (6) at every row into ``Q_DDOT,
    TAU_M, TAU_DES`` and the law's Gram rows into ``GRAM (B, 6)`` (from which
    :func:`_packed_measures` gives the measure); ``GRAD (n,)`` scratch. Compiled without NRT.

    ``sized`` None: the loop :func:`_law_loop` with the sizes at run time (any tree). Otherwise
    (an int, :func:`sized_for`) the same loop with the DGG's sizes (:data:`SPECIALISED_SIZES`) as
    compile-time constants, so that LLVM unrolls the loops over bodies and speeds and folds every
    scratch offset (``70 nb``, ``oM + N * N``, ...): DGG, one state in a compiled loop, 540 -> 323 ns
    (N alone as a constant: 480 ns); NaN rows when the tree is not of those sizes. numba compiles
    one version per type of ``sized`` and prunes the other branch (``is None`` on an argument), so
    a caller compiled for one tree carries one copy of the loop: the cold compile does not grow.
    The joint structure and every number stay data: nothing is generated per device, and one kernel
    serves every tree of those sizes (a ``--param`` sweep's devices too)."""
    if sized is None:
        _law_loop(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, GRAM, GRAD, Q.shape[1] + 3,
                  ti.shape[1])
    elif Q.shape[1] + 3 == 6 and ti.shape[1] == 4:    # SPECIALISED_SIZES: dgg
        _law_loop(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, GRAM, GRAD, 6, 4)
    else:                                              # sized_for would not have asked for it
        for k in range(Q.shape[0]):
            for i in range(Q.shape[1]):
                Q_DDOT[k, i] = np.nan
                TAU_M[k, i] = np.nan
            for i in range(6):
                GRAM[k, i] = np.nan


def sized_for(ti, n):
    """The ``sized`` argument of :func:`_packed_law_rows` for a packed tree ``ti`` with ``n``
    motors: 1 when its sizes are in :data:`SPECIALISED_SIZES`, else None (the generic loop)."""
    return 1 if (n + 3, ti.shape[1]) in SPECIALISED_SIZES else None    # SPECIALISED_SIZES = () turns it off


def _law_loop(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, GRAM, GRAD, N, nb):
    """The loop of :func:`_packed_law_rows` for ``N = n + 3`` generalized speeds and ``nb`` bodies:
    inlined there once per size of the built-in trees with ``N`` and ``nb`` constants, so that
    LLVM unrolls the loops over them and folds the scratch's offsets in the kinematics, the mass
    matrix, Newton-Euler and the law."""
    B, n = Q.shape[0], N - 3
    oM = 70 * nb                               # M and the velocity terms b in the scratch (_views)
    M = buf[oM:oM + N * N]
    b = buf[oM + N * N + 3 * N:oM + N * N + 4 * N][None, :]
    Ia = tf[20 * nb:20 * nb + 9].reshape((3, 3))
    sr = tf[20 * nb + 10:20 * nb + 14]
    gradient = n > 3 and sr[2] > 0.0
    # kinematics -> M -> bias, as in forward_rows: kept inline on purpose; one shared helper taking
    # the scratch views as a tuple was measured at twice the cost per state (0.95 vs 0.44 us)
    for k in range(B):
        if gradient:    # the measure's forward difference (rendering.measure_gradient), null-space steering
            _kinematics(ti, tf, Q, k, buf, nb)
            _mass_matrix(ti, tf, buf, N, nb)
            m_0 = _measure_of(M, N)
            for j in range(n):
                qj = Q[k, j]
                Q[k, j] = qj + 1e-6            # rendering.NS_GRADIENT_STEP
                _kinematics(ti, tf, Q, k, buf, nb)
                _mass_matrix(ti, tf, buf, N, nb)
                Q[k, j] = qj
                GRAD[j] = (_measure_of(M, N) - m_0) / 1e-6
        _kinematics(ti, tf, Q, k, buf, nb)
        _mass_matrix(ti, tf, buf, N, nb)
        _newton_euler(ti, tf, buf, OMEGA, QDOT, OMEGA, QDOT, False, k, b, 0, nb)
        _law(M, b, Ia, sr, OMEGA, DOMEGA, QDOT, GRAD, k, Q_DDOT, TAU_M, TAU_DES, GRAM)


def _render_rows(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0,
                 origin0, Ia, sr, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, MEASURE):
    """:func:`_packed_rows` from tree args (the older entry point)."""
    ti, tf = _repack(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0, origin0, Ia, sr)
    _packed_rows(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, MEASURE, np.empty((Q.shape[0], 6)),
                 np.empty(Q.shape[1]))


def _packed_inverse_rows(ti, tf, Q, OMEGA, QDOT, DOMEGA, QDDOT, buf, TAU):
    """Eq. (5)-(6) by Newton-Euler at every row, into the same rows of ``TAU``."""
    nb = ti.shape[1]
    for k in range(Q.shape[0]):
        _kinematics(ti, tf, Q, k, buf, nb)
        _newton_euler(ti, tf, buf, OMEGA, QDOT, DOMEGA, QDDOT, True, k, TAU, k, nb)


def _inverse_dynamics_rows(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0,
                           axis0, origin0, Q, OMEGA, QDOT, DOMEGA, QDDOT, buf, TAU):
    """:func:`_packed_inverse_rows` from tree args (the older entry point)."""
    ti, tf = _repack(parent, motor, ratio, mass, mtot, active, has_inertia, com0, inertia0, axis0, origin0,
                     np.zeros((3, 3)), np.zeros(4))
    _packed_inverse_rows(ti, tf, Q, OMEGA, QDOT, DOMEGA, QDDOT, buf, TAU)


def _render_one(ti, tf, q, omega, q_dot, domega, buf):
    """One state from the packed tree; returns ``[q_ddot (n), tau_m (n), tau_des (3), measure]`` as
    one array (one array to box instead of three). ``x[None, :]`` rather than ``reshape`` for the
    one-row views: a reshape calls a C helper (~25 ns each)."""
    n = q.shape[0]
    out = np.empty(3 * n + 10)          # the result, then the law's 6 Gram entries and n of GRAD (one allocation)
    _render_one_into(ti, tf, q, omega, q_dot, domega, buf, out)
    return out[:2 * n + 4]


def _render_one_into(ti, tf, q, omega, q_dot, domega, buf, out):
    """:func:`_render_one` into ``out (3 n + 10,)`` (``[q_ddot, tau_m, tau_des, measure]`` then
    6 + n floats of scratch): no allocation, compiled without NRT (the views made here cost nothing)."""
    n = q.shape[0]
    _packed_rows(ti, tf, q[None, :], omega[None, :], q_dot[None, :], domega[None, :], buf,
                 out[0:n][None, :], out[n:2 * n][None, :], out[2 * n:2 * n + 3][None, :], out[2 * n + 3:2 * n + 4],
                 out[2 * n + 4:2 * n + 10][None, :], out[2 * n + 10:3 * n + 10])


def _add_frame_torque(ti, tf, buf, tau_x, out):
    """Eq. (8) asked for ``tau_x`` more torque on the frame, on a :func:`_render_one_into` result
    ``out`` whose state's mass matrix ``buf`` still holds: ``dq = M12^T (M12 M12^T + lambda^2 I)^-1
    tau_x`` is added to its ``q_ddot`` and eq. (6)'s ``M22 dq`` to its ``tau_m``, so that eq. (5)'s
    user torque becomes eq. (7)'s plus ``tau_x`` (``M12 dq = tau_x`` where M12 has full rank). The
    torque loop's correction (:mod:`igen_cli.control.torque_loop`); ``lambda`` as the law's below the
    steering's threshold (:func:`_law`). ``out``'s last ``n`` floats (the law's gradient scratch) are
    overwritten with ``dq``."""
    nb = ti.shape[1]
    n = (out.shape[0] - 10) // 3
    N = n + 3
    oM = 70 * nb
    M = buf[oM:oM + N * N]
    o = 2 * n + 4
    g00, g01, g02, g11, g12, g22 = out[o], out[o + 1], out[o + 2], out[o + 3], out[o + 4], out[o + 5]
    sr = tf[20 * nb + 10:20 * nb + 14]
    if sr[0] > 0.0:
        lam2 = _sr_lambda2(sr, out[2 * n + 3], g00 + g11 + g22)
        g00 += lam2
        g11 += lam2
        g22 += lam2
    y0, y1, y2 = _ldl3_solve(g00, g01, g02, g11, g12, g22, tau_x[0], tau_x[1], tau_x[2])
    dq = out[2 * n + 10:3 * n + 10]
    for i in range(n):
        dq[i] = M[3 + i] * y0 + M[N + 3 + i] * y1 + M[2 * N + 3 + i] * y2
        out[i] += dq[i]
    for i in range(n):
        r = (3 + i) * N + 3
        v = 0.0
        for j in range(n):
            v += M[r + j] * dq[j]
        out[n + i] += v


def _render_one_out(ti, tf, q, omega, q_dot, domega, buf, lane, q_ddot, tau_m, tau_des):
    """:func:`_render_one_into` for ``FastRenderer.render_one``'s call from Python: the results into
    the caller's ``q_ddot (n,)``, ``tau_m (n,)``, ``tau_des (3,)``, the law's scratch in ``lane
    (7 + n,)``; returns the measure, or ``-1.0`` (nothing read or written) when a shape is not the
    tree's (``n`` from ``lane``). Compiled without NRT, returns a float: no array to box, no
    allocation (the fresh outputs come from the caller, 3 ``np.empty`` being cheaper from Python
    than one array returned by numba), 11 arguments being cheaper to unbox than the NRT path's 7."""
    n = lane.shape[0] - 7
    if (q.shape[0] != n or q_dot.shape[0] != n or q_ddot.shape[0] != n or tau_m.shape[0] != n
            or omega.shape[0] != 3 or domega.shape[0] != 3 or tau_des.shape[0] != 3):
        return -1.0
    _packed_rows(ti, tf, q[None, :], omega[None, :], q_dot[None, :], domega[None, :], buf,
                 q_ddot[None, :], tau_m[None, :], tau_des[None, :], lane[0:1], lane[1:7][None, :], lane[7:7 + n])
    return float(lane[0])      # a float also as Python (NUMBA_DISABLE_JIT)


def _render_rows_out(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, GRAD, GRAM, Q_DDOT, TAU_M, TAU_DES, MEASURE,
                     threshold):
    """:func:`_packed_rows` for ``FastRenderer.render_batch``'s call from Python, into the caller's
    fresh outputs (``GRAM (B, 6)``, ``GRAD (n,)`` scratch; ``n`` from ``GRAD``); returns the first
    row whose measure is not ``>= threshold`` (NaN counts as below), ``-1`` when none is, ``-2``
    (nothing read or written) when a shape is not the tree's or the rows differ in number. Compiled
    without NRT, returns an int: no array to box (four were, ~0.3 us each) and no ``(measure >=
    threshold).all()`` in numpy afterwards."""
    B, n = Q.shape[0], GRAD.shape[0]
    if (Q.shape[1] != n or QDOT.shape[1] != n or Q_DDOT.shape[1] != n or TAU_M.shape[1] != n
            or OMEGA.shape[1] != 3 or DOMEGA.shape[1] != 3 or TAU_DES.shape[1] != 3 or GRAM.shape[1] != 6
            or OMEGA.shape[0] != B or QDOT.shape[0] != B or DOMEGA.shape[0] != B or Q_DDOT.shape[0] != B
            or TAU_M.shape[0] != B or TAU_DES.shape[0] != B or GRAM.shape[0] != B or MEASURE.shape[0] != B):
        return -2
    _packed_rows(ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, MEASURE, GRAM, GRAD)
    for k in range(B):
        if not MEASURE[k] >= threshold:
            return k
    return -1


def _inverse_dynamics_one(ti, tf, q, omega, q_dot, domega, q_ddot, buf):
    """Eq. (5)-(6) at one state from the packed tree: ``[tau_a (3), tau_m (n)]``."""
    n = q.shape[0]
    out = np.empty((1, n + 3))
    _packed_inverse_rows(ti, tf, q[None, :], omega[None, :], q_dot[None, :], domega[None, :], q_ddot[None, :], buf,
                         out)
    return out[0]


def _pick(c, a, b):
    """``a`` where ``c > 0`` else ``b`` (NaN ``c``: ``b``): a decision on a value of the state as a
    select, which the generator of :mod:`.specialise` emits as it is (a branch on the state would
    make its trace fail)."""
    return a if c > 0.0 else b


def _cholesky_solve(M, N, TAU, b, row, OUT):
    """``OUT[row] = M^-1 (TAU[row] - b[0])`` for the symmetric positive definite ``M`` (flat N x N,
    row-major), by Cholesky ``M = L L^T`` in place (lower triangle, its diagonal stored as the
    reciprocals ``1 / L_jj``: one division a column instead of one an entry on the solve's critical
    path, 0.22 -> 0.19 us at N = 6 in a compiled loop; the upper triangle is left as is).
    NaN when a pivot is not positive (M is positive definite for any physical tree: it is the
    kinetic energy's Hessian; a non-positive pivot means a massless, inertia-free subtree).

    The pivots' check is a select (:func:`_pick`), not a branch: the solve runs to its end (a
    non-positive pivot's ``1 / sqrt`` is NaN or inf) and the row is NaN at the end, the same
    results as returning at the first bad pivot. So the code has no branch on the state, and the
    generator of :mod:`.specialise` unrolls it with the forward dynamics (the plant's step)."""
    ok = 1.0
    for j in range(N):
        s = M[j * N + j]
        for c in range(j):
            s -= M[j * N + c] * M[j * N + c]
        ok = _pick(s, ok, 0.0)              # stays 1 while every pivot is positive
        r = 1.0 / np.sqrt(s)
        M[j * N + j] = r
        for i in range(j + 1, N):
            s = M[i * N + j]
            for c in range(j):
                s -= M[i * N + c] * M[j * N + c]
            M[i * N + j] = s * r
    for i in range(N):                      # L y = tau - b
        s = TAU[row, i] - b[0, i]
        for c in range(i):
            s -= M[i * N + c] * OUT[row, c]
        OUT[row, i] = s * M[i * N + i]
    for i in range(N - 1, -1, -1):          # L^T x = y
        s = OUT[row, i]
        for c in range(i + 1, N):
            s -= M[c * N + i] * OUT[row, c]
        OUT[row, i] = s * M[i * N + i]
    for i in range(N):
        OUT[row, i] = _pick(ok, OUT[row, i], np.nan)


def forward_rows(ti, tf, motor_inertia, Q, OMEGA, QDOT, TAU, buf, OUT):
    """Forward dynamics at every row: ``OUT[k] = Theta_ddot = (M + diag(0, motor_inertia))^-1
    (TAU[k] - b)`` with ``TAU[k] = [tau_a (3), tau_m (n)]`` (the inverse of eq. 5-6).

    The public compiled kernel, for other numba code (see :attr:`FastDynamics.kernel`): ``ti, tf``
    the packed tree, ``motor_inertia (n,)`` added to the diagonal of ``M22``, ``Q, QDOT (B, n)``,
    ``OMEGA (B, 3)``, ``TAU, OUT (B, 3 + n)`` C-contiguous float64, ``buf`` the scratch of
    :meth:`FastDynamics.scratch` (one per thread). Per state: kinematics, the mass matrix by
    composite inertias, the velocity terms ``b`` by Newton-Euler at zero accelerations (the same
    kernels as the rendering law), then a Cholesky solve."""
    nb, B, n = ti.shape[1], Q.shape[0], Q.shape[1]
    N = n + 3
    oM = 70 * nb
    M = buf[oM:oM + N * N]
    b = buf[oM + N * N + 3 * N:oM + N * N + 4 * N][None, :]
    for k in range(B):
        _kinematics(ti, tf, Q, k, buf, nb)
        _mass_matrix(ti, tf, buf, N, nb)
        _newton_euler(ti, tf, buf, OMEGA, QDOT, OMEGA, QDOT, False, k, b, 0, nb)
        for i in range(n):
            M[(3 + i) * N + 3 + i] += motor_inertia[i]
        _cholesky_solve(M, N, TAU, b, k, OUT)


def _forward_one(ti, tf, motor_inertia, q, omega, q_dot, tau, buf):
    n = q.shape[0]
    out = np.empty((1, n + 3))
    forward_rows(ti, tf, motor_inertia, q[None, :], omega[None, :], q_dot[None, :], tau[None, :], buf, out)
    return out[0]


def _mass_matrix_rows(ti, tf, Q, buf, OUT):
    """Eq. (2)'s ``M`` at every row of ``Q (B, n)`` into ``OUT (B, N * N)`` (row-major): kinematics
    then :func:`_mass_matrix`, the matrix the rendering law and :func:`forward_rows` use."""
    nb, B, n = ti.shape[1], Q.shape[0], Q.shape[1]
    N = n + 3
    oM = 70 * nb
    for k in range(B):
        _kinematics(ti, tf, Q, k, buf, nb)
        _mass_matrix(ti, tf, buf, N, nb)
        for a in range(N * N):
            OUT[k, a] = buf[oM + a]


def _bias_rows(ti, tf, Q, OMEGA, QDOT, buf, OUT):
    """The velocity terms ``b`` of eq. (5)-(6) at every row into ``OUT (B, N)``: Newton-Euler at
    zero accelerations, exactly the ``b`` the rendering law and :func:`forward_rows` use."""
    nb = ti.shape[1]
    for k in range(Q.shape[0]):
        _kinematics(ti, tf, Q, k, buf, nb)
        _newton_euler(ti, tf, buf, OMEGA, QDOT, OMEGA, QDOT, False, k, OUT, k, nb)


# compile every kernel (see the module docstring for why not by decorators)
_scratch_size = njit(**_JIT)(_scratch_size)
_views = njit(**_JIT)(_views)
_kinematics = njit(**_JIT_NO_NRT)(_kinematics)
_mass_matrix = njit(**_JIT_NO_NRT)(_mass_matrix)
_newton_euler = njit(**_JIT_NO_NRT)(_newton_euler)
_measure_inline = njit(inline="always", **_JIT)(_measure)     # the same function, inlined into its callers
_measure = njit(**_JIT)(_measure)
_measures_of_columns = njit(**_JIT_NO_NRT)(_measures_of_columns)
_gram = njit(**_JIT)(_gram)
_measure_of = njit(**_JIT)(_measure_of)
_ldl3_solve = njit(**_JIT)(_ldl3_solve)
_sr_lambda2 = njit(**_JIT)(_sr_lambda2)
_law = njit(**_JIT)(_law)
_sr = njit(**_JIT)(_sr)
_unpack = njit(**_JIT)(_unpack)
_repack = njit(**_JIT)(_repack)
_law_loop = njit(inline="always", **_JIT_NO_NRT)(_law_loop)
_packed_law_rows = njit(**_JIT_NO_NRT)(_packed_law_rows)     # one version per type of ``sized``
_packed_measures = njit(**_JIT_NO_NRT)(_packed_measures)
_packed_rows = njit(**_JIT_NO_NRT)(_packed_rows)
_packed_inverse_rows = njit(**_JIT_NO_NRT)(_packed_inverse_rows)
_render_rows = njit(**_JIT)(_render_rows)
_inverse_dynamics_rows = njit(**_JIT)(_inverse_dynamics_rows)
_render_one_into = njit(**_JIT_NO_NRT)(_render_one_into)
_render_one = njit(**_JIT)(_render_one)
_render_one_out = njit(**_JIT_NO_NRT)(_render_one_out)
_add_frame_torque = njit(**_JIT_NO_NRT)(_add_frame_torque)
_render_rows_out = njit(**_JIT_NO_NRT)(_render_rows_out)
_inverse_dynamics_one = njit(**_JIT)(_inverse_dynamics_one)
_pick = njit(inline="always", **_JIT)(_pick)
_cholesky_solve = njit(**_JIT_NO_NRT)(_cholesky_solve)
forward_rows = njit(**_JIT_NO_NRT)(forward_rows)
_forward_one = njit(**_JIT)(_forward_one)
_mass_matrix_rows = njit(**_JIT_NO_NRT)(_mass_matrix_rows)
_bias_rows = njit(**_JIT_NO_NRT)(_bias_rows)
