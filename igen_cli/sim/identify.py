"""Least-squares identification of a device from a bench log (issue 13: section IV-C done properly).

Unknowns ``p`` (all in SI units):

* per body: mass, centre of mass (3), inertia about it (6: xx yy zz xy xz yz), the tree's own values;
* per motor: Coulomb and viscous friction (:mod:`igen_cli.sim.imperfections`);
* the F/T's offset (3) and scale, as ``kappa = 1 / scale`` and ``o = offset / scale`` (linear);
* the IMU-to-frame alignment (a rotation vector, 3) and the sensing delay (found first by a 1-D
  search, then refined with the rest).

Residuals, over the run phase, both sides low-passed at the comparison cut-off exactly as
:func:`igen_cli.sim.validate.validate` does: frame rows ``kappa tau_ft - o - tau_a(p)`` (eq. 5) and
motor rows ``Kt i - tau_m(p) - J_refl q_ddot - friction`` (eq. 6 plus the drive train), each block
weighted by the inverse of its residual rms (re-estimated at each iteration).

Why not a closed-form regressor: for a floating frame the dynamics are linear in each body's
``(m, m c, I)``, but this model's translational energy is taken about the *fixed system centre of mass*
(section IV-B, ``- P^T P / m_total`` in eq. 2), which is rational in the masses. The regressor is
therefore the Jacobian ``dr/dp``, assembled numerically from the model's own inverse dynamics
(``FastRenderer.inverse_dynamics_batch``) with one perturbed tree per parameter (exact for the
inertias, which enter linearly; first-order for masses and centres of mass), and the problem is
solved by Gauss-Newton (a few iterations: the nonlinearity is weak).

Identifiability: the Jacobian's columns are scaled by each parameter's *resolution* (:data:`RESOLUTION`:
1 % of a body's mass or inertia, 0.5 mm, 0.1 deg, 0.1 ms, ...), so the standard deviation along a
right singular direction is ``sigma / s`` resolution units (``sigma`` the weighted residual's rms,
inflated by ``sqrt(N / N_eff)`` for its autocorrelation: samples low-passed at ``f_c`` are
correlated over ``f_s / (2 f_c)`` samples). Directions resolved to better than one unit are the
identifiable (base) combinations; the others are left at the prior (the device file's value): the
update is a truncated-SVD minimum-norm Gauss-Newton step, in two phases (:data:`STEP_RESOLUTIONS`).
A physical parameter is *identifiable on its own* when its unit vector lies in the identifiable
span (projection >= :data:`SPAN_TOL`), *in combination* when partly (the combinations are
reported), else *not identifiable*, with the motion that would excite it. Confidence intervals: 95 %,
from ``sigma^2 (J^T J)^-1`` on the identifiable span, for the parameters identifiable on their own.

Measured on the simulated bench (``tests/test_validate.py``): masses and centres of mass are not
identifiable from the video experiment at their resolution. They enter eq. (5) only through
``m |c_b - c_system|^2``, ~0.02 % of the torque for the prototype's frame mass +10 % and a 4 mm
offset, far below the log's noise floor (~0.3 % rms: gyro noise through the derivative, wheel encoder
quantization through ``q_ddot``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import IgenError
from ..model.fast import FastRenderer
from ..model.tree import RigidBodyTree
from .imperfections import Imperfections, friction_basis, rotation
from .validate import Measured, reflected_inertia

RESOLUTION = {"mass": 0.01, "com": 5e-4, "inertia": 0.01, "coulomb": 2e-4, "viscous": 2e-5, "ft_kappa": 0.005,
              "ft_offset": 1e-4, "alignment": np.radians(0.1), "delay": 1e-4}
"""The resolution worth identifying each kind of parameter to (masses and inertias: relative to the
body's, at least 0.1 kg and 1e-6 kg m^2; the rest absolute, SI): a direction of the parameters is
*identifiable* when the log determines it to better than one such unit (its standard deviation)."""
SPAN_TOL = 0.98
STEP_RESOLUTIONS = 10.0
"""Gauss-Newton steps use the directions determined to better than this many resolution units (the
first residual holds the unmodelled effects themselves, which would otherwise hide their own
parameters); the final classification uses one unit, at the estimate's residual."""
DELAY_SEARCH_MS = (0.0, 15.0)
INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")
_IJ = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


@dataclass
class Param:
    name: str
    kind: str           # mass, com, inertia, coulomb, viscous, ft_kappa, ft_offset, alignment, delay
    value: float
    scale: float
    body: int = -1
    index: int = -1


def _params(tree, imp: Imperfections, delay_s):
    ps = []
    for b, body in enumerate(tree.bodies):
        size = RESOLUTION["inertia"] * max(float(np.trace(np.asarray(body.inertia))) / 3, 1e-6)
        ps.append(Param(f"{body.name}.mass_kg", "mass", float(body.mass),
                        RESOLUTION["mass"] * max(float(body.mass), 0.1), b))
        for k, a in enumerate("xyz"):
            ps.append(Param(f"{body.name}.com_{a}_m", "com", float(body.com[k]), RESOLUTION["com"], b, k))
        inertia = np.asarray(body.inertia, float)
        for k, key in enumerate(INERTIA_KEYS):
            i, j = _IJ[key]
            ps.append(Param(f"{body.name}.I{key}_kg_m2", "inertia", float(inertia[i, j]), size, b, k))
    for k, m in enumerate(tree.motors):
        ps.append(Param(f"{m}.coulomb_Nm", "coulomb", float(imp.coulomb_Nm[k]), RESOLUTION["coulomb"], index=k))
        ps.append(Param(f"{m}.viscous_Nm_s_per_rad", "viscous", float(imp.viscous_Nm_s_per_rad[k]),
                        RESOLUTION["viscous"], index=k))
    ps.append(Param("ft.kappa (1/scale)", "ft_kappa", 1.0 / imp.ft_scale, RESOLUTION["ft_kappa"]))
    for k, a in enumerate("xyz"):
        ps.append(Param(f"ft.offset_{a} / scale (N m)", "ft_offset", float(imp.ft_offset_Nm[k] / imp.ft_scale),
                        RESOLUTION["ft_offset"],
                        index=k))
    for k, a in enumerate("xyz"):
        ps.append(Param(f"imu.alignment_{a}_rad", "alignment", float(imp.imu_alignment_rad[k]),
                        RESOLUTION["alignment"], index=k))
    ps.append(Param("sensing delay total (s)", "delay", float(delay_s), RESOLUTION["delay"]))
    return ps


def _tree_with(tree: RigidBodyTree, ps, values) -> RigidBodyTree:
    bodies = []
    for b, body in enumerate(tree.bodies):
        mass, com, inertia = body.mass, list(body.com), np.array(body.inertia, float)
        for p, v in zip(ps, values):
            if p.body != b:
                continue
            if p.kind == "mass":
                mass = max(float(v), 0.0)
            elif p.kind == "com":
                com[p.index] = float(v)
            elif p.kind == "inertia":
                i, j = _IJ[INERTIA_KEYS[p.index]]
                inertia[i, j] = inertia[j, i] = float(v)
        bodies.append(dataclasses.replace(body, mass=mass, com=tuple(com), inertia=tuple(map(tuple, inertia))))
    return RigidBodyTree(tuple(bodies), tree.motors, wheels=tree.wheels)


class _Problem:
    """The residual of one log for one set of parameter values."""

    def __init__(self, device, m: Measured, ps, use_motors=True, stride=2):
        self.device, self.m, self.ps = device, m, ps
        self.tree = device.tree
        self.refl = reflected_inertia(device)
        self.rows = np.flatnonzero(m.run)[::stride]
        self.use_motors = use_motors and m.tau_drive is not None
        self.kind = np.array([p.kind for p in ps])
        # the linear parts' regressors (low-passed, rows of the run)
        n = self.tree.n_motors
        c, v = friction_basis(m.dq)
        self.fric = m.lowpass(np.concatenate([c, v], axis=1))[self.rows]     # (R, 2n): coulomb..., viscous...
        self.refl_term = m.lowpass(self.refl * m.ddq)[self.rows]
        self.n = n
        self.w = np.ones(3 + n)

    def model(self, values, tree=None):
        """``(tau_a (R, 3), tau_m (R, n))``: eq. 5-6 of the inertial part at ``values``."""
        ps = self.ps
        tree = tree or _tree_with(self.tree, ps, values)
        al = np.array([values[k] for k, p in enumerate(ps) if p.kind == "alignment"])
        delay = next(values[k] for k, p in enumerate(ps) if p.kind == "delay")
        w, dw = self.m.omega(delay, rotation(al))
        tau = FastRenderer(tree, np.eye(3), threshold=None).inverse_dynamics_batch(
            self.m.q, w, self.m.dq, dw, self.m.ddq)
        tau = self.m.lowpass(tau)[self.rows]
        return tau[:, :3], tau[:, 3:]

    def residual(self, values, inertial=None):
        ps, n = self.ps, self.n
        tau_a, tau_m = self.model(values) if inertial is None else inertial
        kappa = next(values[k] for k, p in enumerate(ps) if p.kind == "ft_kappa")
        off = np.array([values[k] for k, p in enumerate(ps) if p.kind == "ft_offset"])
        ra = kappa * self.m.tau_ft_f[self.rows] - off - tau_a
        parts = [(self.w[:3] * ra).ravel()]
        if self.use_motors:
            cf = np.array([values[k] for k, p in enumerate(ps) if p.kind == "coulomb"])
            vf = np.array([values[k] for k, p in enumerate(ps) if p.kind == "viscous"])
            rm = self.m.tau_drive[self.rows] - tau_m - self.refl_term - self.fric[:, :self.n] * cf - self.fric[:, self.n:] * vf
            parts.append((self.w[3:] * rm).ravel())
        return np.concatenate(parts)

    def reweight(self, values):
        """Each channel (3 frame axes, n motors) weighted by the inverse of its residual rms."""
        self.w = np.ones(3 + self.n)
        r = self.residual(values)
        R = len(self.rows)
        rms = np.sqrt(np.mean(r[:3 * R].reshape(R, 3) ** 2, axis=0))
        if self.use_motors:
            rms = np.concatenate([rms, np.sqrt(np.mean(r[3 * R:].reshape(R, self.n) ** 2, axis=0))])
        self.w[:rms.size] = 1.0 / np.maximum(rms, 1e-12)

    def jacobian(self, values):
        """``dr/dp`` by one-sided differences of the model (exact for the linear parameters)."""
        ps = self.ps
        base_inertial = self.model(values)
        r0 = self.residual(values, base_inertial)
        J = np.empty((r0.size, len(ps)))
        for k, p in enumerate(ps):
            h = p.scale * 1e-4
            v = values.copy()
            v[k] += h
            inertial = self.model(v) if p.kind in ("mass", "com", "inertia", "alignment", "delay") else base_inertial
            J[:, k] = (self.residual(v, inertial) - r0) / h
        return r0, J


@dataclass
class Estimate:
    name: str
    kind: str
    prior: float
    value: float
    ci95: float | None          # half-width, None when not identifiable on its own
    identifiable: str           # "yes", "combination", "no"
    span: float


@dataclass
class Identification:
    device: object
    params: list
    values: np.ndarray
    estimates: list
    singular_values: np.ndarray
    kept: int
    condition_number: float
    condition_number_kept: float
    combinations: list
    cost_before: float
    cost_after: float
    delay_search: dict
    advice: list
    iterations: int

    def value(self, kind, index=-1, body=-1):
        for p, v in zip(self.params, self.values):
            if p.kind == kind and p.index == index and p.body == body:
                return float(v)
        raise KeyError((kind, index, body))

    @property
    def tree(self):
        return _tree_with(self.device.tree, self.params, self.values)

    def imperfections(self, dlpf_delay_s) -> Imperfections:
        def vec(kind):
            return np.array([v for p, v in zip(self.params, self.values) if p.kind == kind])
        kappa = vec("ft_kappa")[0]
        return Imperfections(coulomb_Nm=np.maximum(vec("coulomb"), 0.0),
                             viscous_Nm_s_per_rad=np.maximum(vec("viscous"), 0.0),
                             imu_alignment_rad=vec("alignment"), ft_offset_Nm=vec("ft_offset") / kappa,
                             ft_scale=1.0 / kappa, sensing_delay_s=max(vec("delay")[0] - dlpf_delay_s, 0.0),
                             dlpf_delay_s=dlpf_delay_s)


def _search_delay(prob: _Problem, values, k_delay):
    """1-D search of the delay on the frame rows, the linear F/T parameters fitted at each trial
    (a grid at 0.5 ms, then a parabola through the best three)."""
    grid = np.arange(DELAY_SEARCH_MS[0], DELAY_SEARCH_MS[1] + 1e-9, 0.5) * 1e-3
    ft = prob.m.tau_ft_f[prob.rows]
    costs = []
    for d in grid:
        v = values.copy()
        v[k_delay] = d
        tau_a, _ = prob.model(v)
        A = np.column_stack([ft.ravel()] + [-np.tile(np.eye(3)[a], len(prob.rows)) for a in range(3)])
        x, *_ = np.linalg.lstsq(A, tau_a.ravel(), rcond=None)
        costs.append(float(np.mean((A @ x - tau_a.ravel()) ** 2)))
    costs = np.array(costs)
    i = int(np.clip(np.argmin(costs), 1, len(grid) - 2))
    c0, c1, c2 = costs[i - 1:i + 2]
    den = c0 - 2 * c1 + c2
    step = grid[1] - grid[0]
    d = grid[i] + (0.5 * step * (c0 - c2) / den if den > 0 else 0.0)
    return float(np.clip(d, grid[0], grid[-1])), {"grid_ms": (grid * 1e3).tolist(), "rms_Nm": np.sqrt(costs).tolist(),
                                                  "best_ms": d * 1e3}


_ADVICE = {
    "mass": "masses enter eq. 5 only through the centres of mass' offsets from the system's: larger and "
            "faster gimbal motions (igen run --experiment video with larger amplitudes) excite them",
    "com": "a centre of mass shows when its body is accelerated across it: move the device about all three "
           "axes and swing the gimbals through large angles",
    "inertia": "an inertia shows when its body's angular acceleration has a component on it: move the device "
               "about all three axes (a multi-axis hand motion) while the gimbals sweep",
    "coulomb": "Coulomb and viscous friction separate only if the motor's speed varies: include speed "
               "changes (a wheel spin-up ramp, gimbal sines of two amplitudes)",
    "viscous": "Coulomb and viscous friction separate only if the motor's speed varies: include speed "
               "changes (a wheel spin-up ramp, gimbal sines of two amplitudes)",
    "alignment": "the IMU alignment acts only on the Omega-dependent torque (M11 dOmega/dt and the "
                 "gyroscopic terms), which the gimbals' and wheels' torque dwarfs in the video experiment: "
                 "faster hand rotations about several axes with the gimbals still",
    "ft_kappa": "the F/T scale is fixed against the drives' currents: log the motor currents (i1..)",
    "ft_offset": "the F/T offset needs a log with a rest phase or a zero-mean motion",
    "delay": "the delay needs hand motion at several hertz (it acts on the Omega-dependent torque only)",
}


def identify(device, m: Measured, imperfections: Imperfections, *, iterations=4, use_motors=True
             ) -> Identification:
    """Gauss-Newton with truncated SVD from the device file's values (see the module doc).

    Parameters
    ----------
    device : igen_cli.device.Device
        The model whose values start the search.
    m : Measured
        A log's states (:func:`igen_cli.sim.validate.reconstruct`).
    imperfections : Imperfections
        The ``bench:`` values that start the search.
    iterations : int, optional
        Gauss-Newton iterations.
    use_motors : bool, optional
        Fit the motor rows (eq. 6) too, not only the frame rows (eq. 5).

    Returns
    -------
    Identification
        The estimates, the singular values kept, the condition numbers, the cost before and
        after, the delay search and advice.

    Raises
    ------
    igen_cli.errors.IgenError
        A log with too few usable rows.
    """
    imp = imperfections
    ps = _params(device.tree, imp, imp.sensing_delay_s + imp.dlpf_delay_s)
    values = np.array([p.value for p in ps])
    scales = np.array([p.scale for p in ps])
    prob = _Problem(device, m, ps, use_motors=use_motors)
    if len(prob.rows) < 50:
        raise IgenError("too few run-phase samples to identify anything (at least 100 are needed)")
    k_delay = next(k for k, p in enumerate(ps) if p.kind == "delay")
    prob.reweight(values)
    cost_before = float(np.mean(prob.residual(values) ** 2))
    values[k_delay], search = _search_delay(prob, values, k_delay)
    n_eff_factor = min(1.0, 2 * m.cutoff_hz / m.rate_hz * 2)     # stride 2: rows are 2 samples apart

    def gauss_newton(values, threshold, reweight, sigma_fixed=None):
        it = 0
        for it in range(iterations):
            if reweight:
                prob.reweight(values)
            r, J = prob.jacobian(values)
            U, s, Vt = np.linalg.svd(J * scales, full_matrices=False)
            sigma = sigma_fixed or np.sqrt(np.sum(r ** 2) / max(r.size - len(ps), 1))
            # the std of a unit (one resolution) step along a direction: sigma / s, inflated by
            # sqrt(N / N_eff) for the residual's correlation
            infl = sigma * np.sqrt(1.0 / n_eff_factor)
            keep = int(np.sum(infl / np.maximum(s, 1e-300) < threshold))
            step = -(Vt[:keep].T @ ((U[:, :keep].T @ r) / s[:keep])) * scales
            values = values + step
            if np.all(np.abs(step) <= 1e-3 * scales):
                break
        return values, it + 1

    # phase A: a lenient step (STEP_RESOLUTIONS) so the large unmodelled effects get modelled and
    # the residual's weights and rms come to reflect the noise, not the model error; phase B: from
    # the prior again, with those weights and that noise level, along the directions determined to
    # one resolution unit only (the others stay at the device file's values instead of wandering
    # with the noise)
    values_a, it_a = gauss_newton(values.copy(), STEP_RESOLUTIONS, True)
    prob.reweight(values_a)
    r_a = prob.residual(values_a)
    sigma_a = np.sqrt(np.sum(r_a ** 2) / max(r_a.size - len(ps), 1))     # the noise, the effects modelled
    start = np.array([p.value for p in ps])
    start[k_delay] = values[k_delay]
    values, it_b = gauss_newton(start, 1.0, False, sigma_a)
    it = it_a + it_b - 1
    r, J = prob.jacobian(values)
    cost_after = float(np.mean(r ** 2))
    U, s, Vt = np.linalg.svd(J * scales, full_matrices=False)
    sigma = np.sqrt(np.sum(r ** 2) / max(r.size - len(ps), 1))
    infl = sigma * np.sqrt(1.0 / n_eff_factor)
    keep = int(np.sum(infl / np.maximum(s, 1e-300) < 1.0))
    # covariance on the kept subspace (scaled parameters), at the estimate
    Vk, sk = Vt[:keep], s[:keep]
    cov_s = (Vk.T / sk ** 2) @ Vk * infl ** 2
    span = np.sqrt(np.sum(Vk ** 2, axis=0)) if keep else np.zeros(len(ps))
    estimates, combos = [], []
    for k, p in enumerate(ps):
        ident = "yes" if span[k] >= SPAN_TOL else "combination" if span[k] >= 0.3 else "no"
        ci = float(1.96 * np.sqrt(max(cov_s[k, k], 0.0)) * p.scale) if ident == "yes" else None
        estimates.append(Estimate(p.name, p.kind, p.value, float(values[k]), ci, ident, float(span[k])))
    for i in range(keep):
        v = Vk[i]
        big = np.argsort(-np.abs(v))[:4]
        if np.abs(v[big[0]]) < 0.99:
            combos.append({"singular_value": float(sk[i]),
                           "combination": {ps[j].name: float(v[j]) for j in big if abs(v[j]) > 0.1}})
    advice = sorted({f"{e.name}: {_ADVICE[e.kind]}" for e in estimates if e.identifiable == "no"})
    advice += sorted({f"{e.name} (only in combination with others, see combinations): {_ADVICE[e.kind]}"
                      for e in estimates if e.identifiable == "combination"})
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    cond_k = float(s[0] / s[keep - 1]) if keep else float("inf")
    return Identification(device, ps, values, estimates, s, keep, cond, cond_k, combos, cost_before, cost_after,
                          search, advice, it + 1)


ROUNDING_INERTIA = 1e-9
"""kg m^2: principal moments of an identified body between ``-ROUNDING_INERTIA`` and 0 are rounding
(the DGG's massless gimbals came out at -4e-11, and the file igen wrote was refused as not positive
semi-definite); they are written as 0. A more negative one is kept and the file refused: a real misfit."""


def _psd_at_rounding(inertia):
    """``inertia (3, 3)`` symmetrised, its principal moments in ``[-ROUNDING_INERTIA, 0)`` set to 0,
    and all of it zero when every moment is within rounding (a massless body: noise at 1e-10 kg m^2
    also breaks the triangle inequality the device loader checks)."""
    J = 0.5 * (np.asarray(inertia, float) + np.asarray(inertia, float).T)
    lam, V = np.linalg.eigh(J)
    if np.all(np.abs(lam) <= ROUNDING_INERTIA):
        return np.zeros((3, 3))
    if np.all(lam >= 0) or np.any(lam < -ROUNDING_INERTIA):
        return J
    return (V * np.maximum(lam, 0.0)) @ V.T


def identified_device_data(device, ident: Identification, dlpf_delay_s) -> dict:
    """The device file (a mapping for YAML) with the identified values: the tree written out body by
    body (concept ``tree``, so any concept's identified bodies can be expressed), the original's
    ``motors:``, ``tuning:`` and ``reference_inertia_kg_m2`` kept, and the identified friction, IMU
    alignment, F/T offset and scale and sensing delay in ``bench:``."""
    import copy
    tree = ident.tree
    raw = copy.deepcopy(device.doc.data) if device.doc is not None else {}
    bodies = []
    for b in tree.bodies:
        entry = {"name": b.name, "mass_kg": float(b.mass), "com_m": [float(c) for c in b.com],
                 "inertia_kg_m2": [[float(x) for x in row] for row in _psd_at_rounding(b.inertia)]}
        if b.parent is not None:
            entry.update(parent=b.parent, axis=[float(a) for a in b.axis], origin_m=[float(o) for o in b.origin],
                         motor=b.motor, ratio=float(b.ratio))
        bodies.append(entry)
    imp = ident.imperfections(dlpf_delay_s)
    bench = raw.get("bench") or {}
    bench["sensing_delay_ms"] = float(imp.sensing_delay_s * 1e3)
    bench.setdefault("imu", {})["alignment_deg"] = [float(a) for a in np.degrees(imp.imu_alignment_rad)]
    ft = bench.setdefault("ft", {})
    ft["offset_Nm"] = [float(o) for o in imp.ft_offset_Nm]
    ft["scale"] = float(imp.ft_scale)
    bench.setdefault("motors", {})["friction"] = {
        m: {"coulomb_Nm": float(imp.coulomb_Nm[k]), "viscous_Nm_s_per_rad": float(imp.viscous_Nm_s_per_rad[k])}
        for k, m in enumerate(tree.motors)}
    out = {"concept": "tree", "name": f"{device.name}-identified",
           "description": f"{device.name} identified by igen validate --identify"}
    if raw.get("reference_inertia_kg_m2") is not None:
        out["reference_inertia_kg_m2"] = raw["reference_inertia_kg_m2"]
    out["params"] = {"bodies": bodies, "wheels": list(tree.wheels)}
    for key in ("motors", "tuning"):
        if raw.get(key) is not None:
            out[key] = raw[key]
    out["bench"] = bench
    return out


def report(ident: Identification) -> dict:
    """The identification as JSON-able data.

    Parameters
    ----------
    ident : Identification
        From :func:`identify`.

    Returns
    -------
    dict
        The ``identification`` section of ``igen validate --identify --json`` (README).
    """
    return {
        "iterations": ident.iterations,
        "parameters": [{"name": e.name, "prior": e.prior, "estimate": e.value, "ci95": e.ci95,
                        "identifiable": e.identifiable, "span": e.span} for e in ident.estimates],
        "condition_number": ident.condition_number,
        "condition_number_identifiable": ident.condition_number_kept,
        "identifiable_directions": ident.kept, "parameters_total": len(ident.params),
        "combinations": ident.combinations,
        "delay_search": ident.delay_search,
        "not_identifiable_advice": ident.advice,
        "resolution": {k: float(v) for k, v in RESOLUTION.items()},
    }
