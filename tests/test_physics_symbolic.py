"""The core against a sympy derivation written from the paper's equations, not from igen's code.

For each concept the body angular velocities are written as in the paper (section II-A for the DGG,
with the Rx, Ry coordinate changes; section II-B for the flywheels, with v = Omega x r; section IV-B
for the offset-mass prototype, with v = d/dt r + omega x r in each body's own frame and r measured
from the overall centre of mass, which moves in the frame as the gimbals turn). Then

* T = sum of the bodies' kinetic energies (eq. 1);
* M = d^2 T / dTheta_dot^2 (eq. 2);
* frame rows by eq. (5): tau_a = [M11 M12] Theta_ddot + Omega x ([M11 M12] Theta_dot)
  + [dM11 dM12] Theta_dot;
* motor rows by Lagrange, eq. (6): tau_m = d/dt dT/dq_dot - dT/dq.

Trees that no paper section describes (``_trees.LOPSIDED``, ``GEARED`` and the shipped device
files) get the same derivation from their bodies (``tree_bodies``): each body's pose written as a
product of sympy rotations about its ancestors' joints (joint angle = ratio x motor coordinate), its
angular velocity from ``R^T dR/dt``, its centre of mass measured from the overall one with
``v = d/dt r + Omega x r`` (section IV-B), then the same T, M, eq. (5) and eq. (6).

Everything is lambdified once per tree (``derived``, cached for the session) and compared with
``mass_matrix``/``inverse_dynamics``/``bias``/``kinetic_energy`` of both model backends (the
``backend`` fixture) at random states. The concepts' parameters come from the literal dicts of
``_trees`` (not from the built trees), so a plugin that misplaces a body fails here too.
"""

from functools import lru_cache

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose

from _trees import ALL_TREES, PARAMS, TREE_BODIES, TREES, bodies_of

# One pytest-xdist worker runs this whole file (``--dist loadgroup``, pyproject.toml): each tree's
# Lagrangian (``derived``, 1-6 s of sympy, cached per process) is derived once, not once in each worker
# that gets some of its tests.
pytestmark = pytest.mark.xdist_group("physics_symbolic")

N_STATES = 12


# --- the paper's building blocks ------------------------------------------------------------------

def Rx(a):
    c, s = sp.cos(a), sp.sin(a)
    return sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = sp.cos(a), sp.sin(a)
    return sp.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = sp.cos(a), sp.sin(a)
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


E1, E2, E3 = sp.Matrix([1, 0, 0]), sp.Matrix([0, 1, 0]), sp.Matrix([0, 0, 1])


def inertia(value):
    """A literal ``[Ixx, Iyy, Izz]`` or 3x3 list as a sympy matrix."""
    if all(not isinstance(v, (list, tuple)) for v in value):
        return sp.diag(*[sp.Float(v) for v in value])
    return sp.Matrix([[sp.Float(v) for v in row] for row in value])


def vec(value):
    return sp.Matrix([sp.Float(v) for v in value])


def body_props(p):
    """(mass, inertia at home, com at home) of a literal body dict; absent bodies are massless."""
    if p is None:
        return sp.Float(0), sp.zeros(3, 3), sp.zeros(3, 1)
    return sp.Float(p["mass_kg"]), inertia(p["inertia_kg_m2"]), vec(p.get("com_m", [0, 0, 0]))


class Symbols:
    """Omega, its derivative, and the motor coordinates, rates and accelerations."""

    def __init__(self, n):
        self.omega = sp.Matrix(sp.symbols("wx wy wz", real=True))
        self.domega = sp.Matrix(sp.symbols("dwx dwy dwz", real=True))
        self.q = sp.Matrix(sp.symbols(f"q0:{n}", real=True))
        self.qd = sp.Matrix(sp.symbols(f"qd0:{n}", real=True))
        self.qdd = sp.Matrix(sp.symbols(f"qdd0:{n}", real=True))

    def ddt(self, expr):
        """Time derivative of an expression of q only (d/dt r in section IV-B)."""
        return sum((sp.diff(expr, qk) * qdk for qk, qdk in zip(self.q, self.qd)), sp.zeros(*expr.shape))


# --- the bodies of each concept: (mass, [v], [omega], [I]) in the frame the paper writes them in ------

def dgg_bodies(p, S):
    """Section II-A: concentric serial spherical mechanism, XYZ Euler angles (phi, theta, psi)."""
    phi, theta, psi = S.q
    dphi, dtheta, dpsi = S.qd
    w_f = S.omega                                   # [w_f]_B
    w_g1 = dphi * E1 + Rx(phi).T * w_f              # [w_g1]_1
    w_g2 = dtheta * E2 + Ry(theta).T * w_g1         # [w_g2]_2
    w_w = dpsi * E3 + w_g2                          # [w_w]_2
    _, I_f, _ = body_props(p["frame"])
    _, I_g1, _ = body_props(p.get("gimbal1"))
    _, I_g2, _ = body_props(p.get("gimbal2"))
    _, I_w0, _ = body_props(p["flywheel"])
    I_w = Rz(psi) * I_w0 * Rz(psi).T               # [I_w]_2: the wheel turned by psi in gimbal 2
    zero = sp.Float(0)
    return [(zero, sp.zeros(3, 1), w, I) for w, I in ((w_f, I_f), (w_g1, I_g1), (w_g2, I_g2), (w_w, I_w))]


def flywheels_bodies(p, S):
    """Section II-B with section III's six rings (a pair per axis, both on the axis' motor)."""
    f, r = p["frame"], p["ring"]
    w_f = S.omega
    _, I_f, _ = body_props(f)
    bodies = [(sp.Float(0), sp.zeros(3, 1), w_f, I_f)]
    m = sp.Float(r["mass_kg"])
    d = sp.Float(r["offset_m"])
    Ia, It = sp.Float(r["axial_inertia_kg_m2"]), sp.Float(r["transverse_inertia_kg_m2"])
    for k, e in enumerate((E1, E2, E3)):
        I_w = sp.diag(*[Ia if j == k else It for j in range(3)])   # [I_wi]_B
        w_w = S.qd[k] * e + w_f                                     # [w_wi]_B
        for sign in (1, -1):
            r_w = sign * d * e                                      # [r_wi]_B
            v_w = w_f.cross(r_w)                                    # [v_wi]_B = [w_f]_B x [r_wi]_B
            bodies.append((m, v_w, w_w, I_w))
    return bodies


def offset_mass_bodies(p, S):
    """Section IV-B: the DGG's angular velocities; centres of mass measured from the overall centre
    of mass and expressed in each body's own frame, v = d/dt [r] + [omega] x [r]."""
    phi, theta = S.q[0], S.q[1]
    psis, dpsis = S.q[2:], S.qd[2:]
    dphi, dtheta = S.qd[0], S.qd[1]
    w_f = S.omega
    w_g1 = dphi * E1 + Rx(phi).T * w_f
    w_g2 = dtheta * E2 + Ry(theta).T * w_g1
    R1 = Rx(phi)
    R2 = Rx(phi) * Ry(theta)
    m_f, I_f, c_f = body_props(p["frame"])
    m_g1, I_g1, c_g1 = body_props(p["gimbal1"])
    m_g2, I_g2, c_g2 = body_props(p["gimbal2"])
    wheels = [body_props(w) for w in p["flywheels"]]
    assert not p["coupled"] and len(psis) == len(wheels)
    # overall centre of mass in frame coordinates at configuration q
    m_tot = m_f + m_g1 + m_g2 + sum(m for m, _, _ in wheels)
    moment = m_f * c_f + m_g1 * R1 * c_g1 + m_g2 * R2 * c_g2
    for (m, _, c), psi in zip(wheels, psis):
        moment += m * R2 * Rz(psi) * c
    c_sys = moment / m_tot

    def velocity(r, w):
        return S.ddt(r) + w.cross(r)

    r_f = c_f - c_sys                         # [r_f]_B
    r_g1 = c_g1 - R1.T * c_sys                # [r_g1]_1
    r_g2 = c_g2 - R2.T * c_sys                # [r_g2]_2
    bodies = [(m_f, velocity(r_f, w_f), w_f, I_f),
              (m_g1, velocity(r_g1, w_g1), w_g1, I_g1),
              (m_g2, velocity(r_g2, w_g2), w_g2, I_g2)]
    for (m, I0, c), psi, dpsi in zip(wheels, psis, dpsis):
        w_w = dpsi * E3 + w_g2                # [w_w]_2
        I_w = Rz(psi) * I0 * Rz(psi).T        # [I_w]_2
        r_w = Rz(psi) * c - R2.T * c_sys      # [r_w]_2
        bodies.append((m, velocity(r_w, w_g2), w_w, I_w))
    return bodies


def hat(a):
    return sp.Matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def vee(A):
    """The vector of a skew matrix: ``vee(hat(w)) == w``."""
    return sp.Matrix([A[2, 1], A[0, 2], A[1, 0]])


def tree_bodies(bodies, motors, S):
    """Any tree given body by body (home configuration, frame coordinates B): the pose of body i is
    ``(R_i, t_i) = (R_p, t_p) (E_i, o_i - E_i o_i)`` with ``E_i`` the rotation by ``ratio_i q_m``
    about its joint axis through the joint's origin ``o_i``; [w_i]_i = R_i^T Omega + vee(R_i^T dR_i/dt)
    (B rotates at Omega, the body relative to B at R_i^T dR_i/dt), its inertia is the home one in its
    own frame, and its centre-of-mass velocity relative to the overall centre of mass is
    ``v = d/dt r + Omega x r`` in B (section IV-B)."""
    pose = {}
    frames = []
    for b in bodies:
        if b.get("parent") is None:
            R, t = sp.eye(3), sp.zeros(3, 1)
        else:
            Rp, tp = pose[b["parent"]]
            angle = sp.Float(b["ratio"]) * S.q[list(motors).index(b["motor"])]
            K = hat(vec(b["axis"]))
            E = sp.eye(3) + sp.sin(angle) * K + (1 - sp.cos(angle)) * K * K
            o = vec(b["origin"])
            R, t = Rp * E, Rp * (o - E * o) + tp
        pose[b["name"]] = (R, t)
        frames.append((sp.Float(b["mass"]), R, R * vec(b["com"]) + t, inertia(b["inertia"])))
    m_tot = sum(m for m, *_ in frames)
    c_sys = sum((m * c for m, _, c, _ in frames), sp.zeros(3, 1)) / m_tot
    out = []
    for m, R, c, I in frames:
        r = c - c_sys
        w = R.T * S.omega + vee(R.T * S.ddt(R))
        out.append((m, S.ddt(r) + S.omega.cross(r), w, I))
    return out


BODIES = {"dgg": (dgg_bodies, 3), "flywheels": (flywheels_bodies, 3), "offset_mass": (offset_mass_bodies, 4)}
GENERIC = sorted(name for name in ALL_TREES if name not in BODIES)


# --- eq. (1), (2), (5), (6) and lambdify, once per concept ---------------------------------------------

def energy(bodies):
    """Eq. (1): T = sum of 1/2 m v.v + 1/2 w.I w over the bodies."""
    return sum(((m * (v.T * v)[0, 0] + (w.T * I * w)[0, 0]) / 2 for m, v, w, I in bodies), sp.Float(0))


class Lagrangian:
    """T (eq. 1), M = d^2T/dTheta_dot^2 (eq. 2), the frame rows of eq. (5) and the motor rows of
    eq. (6) for ``T = sum 1/2 m v.v + 1/2 w.I w`` over the paper's bodies.

    Each body's v and w are linear in Theta_dot: ``v = A(q) Theta_dot``, ``w = B(q) Theta_dot``, with
    A, B the sympy Jacobians of the paper's expressions. sympy differentiates A, B and the inertia
    I(q) with respect to every q_k; those pieces are lambdified and the chain rule is assembled in
    numpy, exactly:

    * ``M = sum m A^T A + B^T I B`` (the Hessian of T),
    * ``dM/dt = sum_k dM/dq_k q_dot_k`` by the product rule,
    * ``dT/dq_k = sum m v.(dA/dq_k Theta_dot) + w.I (dB/dq_k Theta_dot) + 1/2 w.(dI/dq_k) w``.

    (A literal ``sp.hessian`` of T and its Lagrange derivatives take minutes on the prototype, whose
    T carries the moving centre of mass in every body; the last test of this file checks the two
    routes agree where the literal one is affordable.) ``T`` itself is also lambdified literally.
    """

    def __init__(self, bodies, S):
        speeds = sp.Matrix(list(S.omega) + list(S.qd))
        self.n = len(S.q)
        self.masses = np.array([float(m) for m, *_ in bodies])
        self.T = sp.lambdify([list(S.q), list(S.omega), list(S.qd)], energy(bodies), "numpy", cse=True)
        pieces = []
        for m, v, w, I in bodies:
            A, B = v.jacobian(speeds), w.jacobian(speeds)
            pieces += [A, B, I] + [X.diff(qk) for qk in S.q for X in (A, B, I)]
        self._pieces = sp.lambdify([list(S.q)], pieces, "numpy", cse=True)

    def parts(self, q):
        """Per body: A, B, I and the lists dA/dq_k, dB/dq_k, dI/dq_k (numpy, at q)."""
        flat = [np.array(x, float) for x in self._pieces(q)]
        per = 3 + 3 * self.n
        for b in range(len(self.masses)):
            chunk = flat[b * per:(b + 1) * per]
            yield self.masses[b], chunk[0], chunk[1], chunk[2], chunk[3::3], chunk[4::3], chunk[5::3]

    def M(self, q):
        return sum(m * A.T @ A + B.T @ I @ B for m, A, B, I, *_ in self.parts(q))

    def tau(self, q, omega, qd, domega, qdd):
        """Eq. (5) (frame rows) and eq. (6) (motor rows)."""
        speeds = np.concatenate([omega, qd])
        accels = np.concatenate([domega, qdd])
        N = 3 + self.n
        M, Mdot, dT_dq = np.zeros((N, N)), np.zeros((N, N)), np.zeros(self.n)
        for m, A, B, I, dA, dB, dI in self.parts(q):
            Ad = sum(dA[k] * qd[k] for k in range(self.n))
            Bd = sum(dB[k] * qd[k] for k in range(self.n))
            Id = sum(dI[k] * qd[k] for k in range(self.n))
            M += m * A.T @ A + B.T @ I @ B
            Mdot += m * (Ad.T @ A + A.T @ Ad) + Bd.T @ I @ B + B.T @ Id @ B + B.T @ I @ Bd
            v, w = A @ speeds, B @ speeds
            for k in range(self.n):
                dT_dq[k] += m * v @ (dA[k] @ speeds) + w @ I @ (dB[k] @ speeds) + w @ dI[k] @ w / 2
        h = M[:3] @ speeds                                                      # [M11 M12] Theta_dot
        tau_a = M[:3] @ accels + np.cross(omega, h) + Mdot[:3] @ speeds         # eq. (5)
        tau_m = M[3:] @ accels + Mdot[3:] @ speeds - dT_dq                      # eq. (6)
        return np.concatenate([tau_a, tau_m])


@lru_cache(maxsize=None)
def derived(name):
    """The paper's Lagrangian of tree ``name``, derived once per session."""
    if name in BODIES:
        make_bodies, n = BODIES[name]
        S = Symbols(n)
        return Lagrangian(make_bodies(PARAMS[name], S), S)
    tree = ALL_TREES[name]()
    bodies, motors = TREE_BODIES.get(name) or (bodies_of(tree), tree.motors)
    S = Symbols(len(motors))
    return Lagrangian(tree_bodies(bodies, motors, S), S)


def random_states(n, seed, count=N_STATES):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (count, n))
    omega = rng.normal(0, 3.0, (count, 3))
    qd = rng.normal(0, 10.0, (count, n))
    qd[:, -1] += 50.0  # a wheel spinning near 500 RPM
    domega = rng.normal(0, 20.0, (count, 3))
    qdd = rng.normal(0, 50.0, (count, n))
    return q, omega, qd, domega, qdd


def close(actual, expected, rtol=1e-9):
    """Relative agreement, with an absolute floor scaled by the expected values' size."""
    expected = np.asarray(expected, float)
    assert_allclose(actual, expected, rtol=rtol, atol=rtol * np.max(np.abs(expected)))


CONCEPT_NAMES = sorted(BODIES) + GENERIC


@pytest.fixture(scope="module", params=CONCEPT_NAMES)
def concept(request):
    return request.param, ALL_TREES[request.param](), derived(request.param)


def test_mass_matrix_matches_paper_hessian(concept, backend):
    name, tree, sym = concept
    q, *_ = random_states(sym.n, 1)
    ours = backend.mass_matrix(tree, q)
    for k in range(len(q)):
        close(ours[k], np.array(sym.M(q[k]), float))


def test_kinetic_energy_matches_paper_sum(concept, backend):
    name, tree, sym = concept
    q, omega, qd, _, _ = random_states(sym.n, 2)
    ours = backend.kinetic_energy(tree, q, omega, qd)
    theirs = [sym.T(q[k], omega[k], qd[k]) for k in range(len(q))]
    close(ours, theirs)


def test_inverse_dynamics_matches_eq5_and_eq6(concept, backend):
    name, tree, sym = concept
    q, omega, qd, domega, qdd = random_states(sym.n, 3)
    ours = backend.inverse_dynamics(tree, q, omega, qd, domega, qdd)
    for k in range(len(q)):
        theirs = np.array(sym.tau(q[k], omega[k], qd[k], domega[k], qdd[k]), float)
        close(ours[k, :3], theirs[:3])      # frame rows, eq. (5)
        close(ours[k, 3:], theirs[3:])      # motor rows, eq. (6)


def test_inverse_dynamics_velocity_terms_alone(concept, backend):
    """Zero accelerations isolate Omega x h + dM Theta_dot - dT/dq, the gyroscopic terms that carry
    the inertia-generator effect, so a slip there cannot hide behind the M Theta_ddot term."""
    name, tree, sym = concept
    q, omega, qd, domega, qdd = random_states(sym.n, 4)
    zero3, zeron = np.zeros_like(domega), np.zeros_like(qdd)
    ours = backend.bias(tree, q, omega, qd)
    close(backend.inverse_dynamics(tree, q, omega, qd, zero3, zeron), ours, 1e-12)
    for k in range(len(q)):
        theirs = np.array(sym.tau(q[k], omega[k], qd[k], zero3[k], zeron[k]), float)
        close(ours[k], theirs)


def test_rendering_law_solves_the_symbolic_eq5_and_eq6(concept, law_backend):
    """Every implementation of the law (the kernel generated for the tree too) against the sympy
    derivation: with its q_ddot the symbolic eq. (5) gives tau_des = I_a Omega_dot + Omega x I_a
    Omega (eq. 7), the symbolic eq. (6) its tau_m, and q_ddot is the minimum-norm solution (in the
    row space of the symbolic M12, eq. 8)."""
    name, tree, sym = concept
    if sym.n < 3:
        pytest.skip("M12 has rank < 3: not a renderer")
    q, omega, qd, domega, _ = random_states(sym.n, 7)
    q = np.clip(q, -1.2, 1.2)                 # away from the gimbal lock of the DGG-like trees
    Ia = np.array([[6.0e-3, 0.3e-3, -0.2e-3], [0.3e-3, 5.0e-3, 0.1e-3], [-0.2e-3, 0.1e-3, 7.0e-3]])
    r = law_backend.render(tree, q, omega, qd, domega, Ia, threshold=None)
    for k in range(len(q)):
        theirs = np.array(sym.tau(q[k], omega[k], qd[k], domega[k], r.q_ddot[k]), float)
        want = Ia @ domega[k] + np.cross(omega[k], Ia @ omega[k])
        close(r.tau_des[k], want)
        close(theirs[:3], want)
        close(r.tau_m[k], theirs[3:])
        M12 = np.array(sym.M(q[k]), float)[:3, 3:]
        y = np.linalg.lstsq(M12.T, r.q_ddot[k], rcond=None)[0]
        close(M12.T @ y, r.q_ddot[k])


def test_offset_mass_really_moves_its_centre_of_mass():
    """Guard on the fixture: the prototype-like device's COM must move in the frame as the gimbals
    and wheels turn (otherwise section IV-B's d/dt r terms would not be exercised)."""
    from igen_cli.model.dynamics import kinematics
    tree = TREES["offset_mass"]()
    q = random_states(4, 5, 2)[0]
    kin = kinematics(tree, q)
    c = np.einsum("b,kbx->kx", tree.mass, kin.com) / tree.total_mass
    assert np.linalg.norm(c[0] - c[1]) > 1e-3


@pytest.mark.parametrize("name", ["dgg", "flywheels"])
def test_chain_rule_derivation_is_the_literal_lagrangian(name):
    """Guard on this file's own derivation: where sympy is fast enough, the literal route
    (sp.hessian of T, then d/dt dT/dTheta_dot - dT/dq term by term) gives the same M and torques as
    ``Lagrangian``'s chain rule."""
    make_bodies, n = BODIES[name]
    S = Symbols(n)
    T = energy(make_bodies(PARAMS[name], S))
    speeds = list(S.omega) + list(S.qd)
    accels = sp.Matrix(list(S.domega) + list(S.qdd))
    M = sp.hessian(T, speeds)
    p = sp.Matrix([sp.diff(T, s) for s in speeds])
    dp = M * accels + S.ddt(p)                       # d/dt dT/dTheta_dot
    tau_a = dp[:3, 0] + S.omega.cross(p[:3, 0])
    tau_m = dp[3:, 0] - sp.Matrix([sp.diff(T, qk) for qk in S.q])
    args = [list(S.q), list(S.omega), list(S.qd), list(S.domega), list(S.qdd)]
    M_f = sp.lambdify([args[0]], M, "numpy", cse=True)
    tau_f = sp.lambdify(args, list(tau_a) + list(tau_m), "numpy", cse=True)
    sym = derived(name)
    states = random_states(n, 6, 5)
    for k in range(5):
        x = [s[k] for s in states]
        close(np.array(sym.M(x[0]), float), np.array(M_f(x[0]), float), 1e-12)
        close(np.array(sym.tau(*x), float), np.array(tau_f(*x), float), 1e-12)
