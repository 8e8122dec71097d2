"""The loop through the gyro, linearised: frame and hand, motors, the rendering law, the sensor chain
(issue 9; brief s5 ratefilter).

The bench closes a loop that no PID design sees: the gyro measures the frame's rate, the rate filter
(:class:`~igen_cli.control.estimator.RateFilter`) makes ``Omega`` and ``Omega_dot`` of it, eq. (8)
turns them into motor references (:func:`~igen_cli.control.reference.advance_reference`: the wheels'
gyroscopic cancellation ``Omega x h``, the rendered ``Delta I Omega_dot``, the lead), the PIDs and the
feed-forward into motor torques, whose reaction moves the frame in the hand, which the gyro measures
``1.9 + 1`` ms later (the DLPF's register-map delay and the line). :func:`closed_loop` builds that
loop as one discrete state space at the loop rate, from the same pieces the bench runs:

* the **plant**: the device's forward dynamics (:class:`~igen_cli.model.compiled.forward.FastDynamics`,
  the drives' reflected inertia on ``M22``), held by the hand of :mod:`igen_cli.control.hand` (a
  spring-damper of the simulated bench's: ``K = I_ref w^2``, ``D = 2 zeta I_ref w``), linearised by
  central differences at the device at rest with its wheels at speed, and the DLPF's first-order
  part; discretised with the zero-order hold of the drives (python-control ``c2d``);
* the **sensor chain**: the DLPF's dead time and the serial line as whole ticks plus the linear
  interpolation the simulated gyro makes (:mod:`igen_cli.control.gyro_dlpf`), the drives' velocity
  observer (200 Hz);
* the **controller**: one tick of the bench's own kernels -- :func:`~igen_cli.control.estimator.svf_step`,
  :func:`~igen_cli.control.reference.advance_reference` (RK4 of eq. 8 over the tick, with the lead),
  :func:`~igen_cli.control.joint_observer.observe`, :func:`~igen_cli.control.pid.pid_step` --
  linearised by central differences around the same rest state.

The closed loop's eigenvalues give each mode's growth rate and frequency (:func:`dominant_mode`).
``paths`` cuts the law's inputs one at a time (``"omega"``: the gyroscopic cancellation and the
``Omega x I_a Omega`` terms; ``"omega_dot"``: ``Delta I Omega_dot``; ``"lead"``: the lead's
``lead Omega_dot``), which is how ``tests/test_rate_loop.py`` names the loop that goes unstable.

The same loop driven by the hand (its spring-damper pulling the frame to a held attitude) gives
the rendering error per frequency (:func:`rendering_error`: the torque the hand feels against eq.
(7) along the frame's true motion, as the bench's judge measures it): on the simulated bench, DGG
at 2000 rpm and I_t, a 10 deg 1 Hz eq. 9 motion, leads of 5.0 / 6.0 / 6.9 / 7.5 ms: model 4.5 /
0.7 / 4.7 / 7.5 %, bench 4.7 / 1.0 / 4.7 / 7.6 % in band. :func:`design_lead` designs the Omega
lead on it, :func:`choose_cutoff` the rate filter's cut-off (with that lead).

Not in the model: the nutation damper of the references (:mod:`igen_cli.control.nutation`: a
high-pass at a third of the references' nutation mode, 22 Hz for the DGG at 2000 rpm, and a rate
gain of about 9/s: small beside this loop's 20/s decay margin; the model's nutation mode is neutral
without it, +-0.1/s), the washout (cut-offs below 5 Hz, nothing at the loop's tens of Hz), noise and
quantization, the drives' current limit, the motion itself (the linearisation is at rest; along the
paper's motion the gimbals turn a few tens of degrees).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import joint_observer, model_observer
from .estimator import RateFilter, estimate_lag_s, omega_lead_s
from .estimator import cutoff_hz as default_cutoff
from .gyro_dlpf import dlpf_setting
from .hand import HAND_DAMPING, HAND_FREQUENCY_HZ
from .pid import pid_step
from .sensors import VELOCITY_OBSERVER_HZ, measurement_noise
from .reference import advance_reference
from ..model.compiled.entries import kernel as tree_kernel
from ..model.compiled.forward import FastDynamics
from ..model.compiled.renderer import FastRenderer
from ..model.dynamics import mass_matrix
from ..device import reflected_inertia

PATHS = ("omega", "omega_dot", "lead")


class Mode(NamedTuple):
    """A closed-loop mode: growth rate (1/s, > 0 grows), frequency (Hz), eigenvalue ``z``."""

    growth_per_s: float
    frequency_hz: float
    z: complex


class LoopModel(NamedTuple):
    """The linearised loop's pieces (discrete, period ``dt``): ``plant`` (python-control ``ss``
    from motor torques to ``[gyro used (3), encoder angles (n), drive speeds (n)]``), ``controller``
    (``ss`` from those measurements to motor torques), and the closed loop's ``A``; its input
    input is the hand's ``[theta_p, Omega_p]`` (the attitude and rate it holds the frame to), a
    continuous signal entering the plant's first rows through ``hand = (A_c, B_c, A_d)`` (the
    plant's continuous dynamics, hand columns and ``exp(A_c dt)``: :func:`hand_input` samples it
    exactly); its outputs ``C x
    + D u`` are ``[tau_hand, Omega_dot, Omega]`` (3 each: what the hand feels, and the frame's true
    motion), for :func:`rendering_error`. ``torque_in (nx, 3)``: the closed loop's input matrix of
    the torque loop's correction ``u`` (:mod:`igen_cli.control.torque_loop`, asked of the law on
    top of eq. 7); ``torque_des``, ``torque_hand (3, nx)``: the tick's eq. (7) torque and the hand's
    (what an ideal F/T reads) from the closed loop's state, whose difference that loop integrates."""

    plant: object
    controller: object
    A: np.ndarray
    dt: float
    hand: tuple = None
    C: np.ndarray = None
    D: np.ndarray = None
    torque_in: np.ndarray = None
    torque_des: np.ndarray = None
    torque_hand: np.ndarray = None
    noise_in: np.ndarray = None
    noise_out: np.ndarray = None


def _jacobian(f, x0, eps):
    y0 = f(x0)
    J = np.empty((y0.size, x0.size))
    for i in range(x0.size):
        d = np.zeros_like(x0)
        d[i] = eps[i]
        J[:, i] = (f(x0 + d) - f(x0 - d)) / (2 * eps[i])
    return J


def _plant(device, refl, q0, qd0, dt, dlpf_tau, hand_inertia, omega0, tau_a0, tau_m0):
    """Continuous ``[theta, Omega, q, q_dot, lp]`` linearised (see module) at the frame's rate
    ``omega0``, the hand's torque ``tau_a0`` and the motors' ``tau_m0``, discretised by ZOH.

    Inputs ``[tau_m (n), theta_p (3), Omega_p (3)]``: the motor torques and the hand's own
    (prescribed) attitude and rate, which its spring-damper pulls the frame to. Returns ``(A, B,
    C_hand)``: ``C_hand`` gives ``[tau_hand (3), Omega_dot (3)]`` from ``[x, u]`` (the torque the
    hand feels and the frame's acceleration, for the rendering error of :func:`rendering_error`)."""
    import control

    tree = device.tree
    n = tree.n_motors
    dyn = FastDynamics(tree, motor_inertia=refl)
    w = 2 * np.pi * HAND_FREQUENCY_HZ
    K, D = hand_inertia * w * w, 2 * HAND_DAMPING * hand_inertia * w
    nx = 9 + 2 * n

    def hand(x):
        th, om, thp, omp = x[0:3], x[3:6], x[nx + n:nx + n + 3], x[nx + n + 3:nx + n + 6]
        return tau_a0 + K * (thp - th) + D * (omp - (om - omega0))

    def f(x):
        om, q, qd, lp, tau = x[3:6], x[6:6 + n], x[6 + n:6 + 2 * n], x[6 + 2 * n:nx], x[nx:nx + n]
        dom, dqd = dyn.forward_one(q, om, qd, hand(x), tau)
        return np.concatenate([om, dom, qd, dqd, (om - lp) / dlpf_tau])

    x0 = np.concatenate([np.zeros(3), omega0, q0, qd0, omega0, tau_m0, np.zeros(6)])
    J = _jacobian(f, x0, np.full(x0.size, 1e-6))
    A, B = J[:, :nx], J[:, nx:]
    C_hand = np.vstack([_jacobian(hand, x0, np.full(x0.size, 1e-6)), J[3:6]])
    sysd = control.c2d(control.ss(A, B[:, :n], np.eye(nx), np.zeros((nx, n))), dt, method="zoh")
    Ad = np.asarray(sysd.A)
    return Ad, np.asarray(sysd.B), (A, B[:, n:], Ad), C_hand


def _observer_size(mo):
    """The model observer's states in the linearised tick: ``Omega_hat, Omega_dot_hat, beta``, the
    ``D`` past ``Omega_hat`` its gyro is compared with, the drives' torques of the last tick."""
    return 0 if mo is None else 9 + 3 * int(mo[model_observer.MO_DELAY])


def _controller_tick(device, inertia_a, params, observed, inv_inertia, obs_gain, refl, filt, lead, dt, paths,
                     mo=None):
    """The bench's controller tick as a function of ``[state, inputs] -> [state', torque, tau_des]``
    (state: filter ``x1, x2``, references ``q_ref, q_dot_ref``, PID ``i, d, e_prev``, observer ``q, v,
    a``, then the model observer's (``mo`` its state array, None: the rate filter's estimate;
    :func:`_observer_size`) and the torques; inputs: gyro, encoders, drive speeds, with ``mo`` the
    F/T's reading, the torque loop's correction ``u``)."""
    tree = device.tree
    n = tree.n_motors
    r = FastRenderer(tree, inertia_a, threshold=None)
    fwd = tree_kernel("forward", r._ti, r._tf, n) if mo is not None else None    # the bench's kernels
    law_k = tree_kernel("law", r._ti, r._tf, n)
    wash = np.zeros((5, n))
    a, b = filt._a, filt._b
    use_om, use_dom, use_lead = (p in paths for p in PATHS)
    no = _observer_size(mo)
    D = 0 if mo is None else int(mo[model_observer.MO_DELAY])
    kt = None if mo is None else mo[model_observer.MO_FWD + 2 * (3 + n):model_observer.MO_FWD + 2 * (3 + n) + n]

    def tick(x):
        x1, x2 = x[0:3].copy(), x[3:6].copy()
        ref = np.array([x[6:6 + n], x[6 + n:6 + 2 * n]])
        pid = np.array([x[6 + 2 * n:6 + 3 * n], x[6 + 3 * n:6 + 4 * n], x[6 + 4 * n:6 + 5 * n]])
        obs = joint_observer.state(observed, inv_inertia)
        obs[0:3] = x[6 + 5 * n:6 + 8 * n].reshape(3, n)
        o = 6 + 8 * n
        xo, tau_prev = x[o:o + no], x[o + no:o + no + (n if no else 0)]
        o += no + (n if no else 0)
        gyro, pos, vel = x[o:o + 3], x[o + 3:o + 3 + n], x[o + 3 + n:o + 3 + 2 * n]
        o += 3 + 2 * n
        tau_ft = x[o:o + 3] if no else None
        o += 3 if no else 0
        u = x[o:o + 3].copy()
        # the estimator, as RateFilter.update (svf_step on the same coefficients)
        x1n = a[0] * x1 + a[1] * x2 + b[0] * gyro
        x2n = a[2] * x1 + a[3] * x2 + b[1] * gyro
        if no:      # the model observer, as the bench's tick (observer_step), its line holding the D past
            m = mo.copy()
            M = model_observer
            m[M.MO_HEAD] = 0.0
            m[M.MO_OM:M.MO_OM + 3], m[M.MO_DOM:M.MO_DOM + 3], m[M.MO_BETA:M.MO_BETA + 3] = xo[0:3], xo[3:6], xo[6:9]
            for j in range(1, D + 1):
                i = (-j) % M.MAX_DELAY_TICKS
                m[M.MO_LINE + 3 * i:M.MO_LINE + 3 * i + 3] = xo[9 + 3 * (j - 1):12 + 3 * (j - 1)]
            x1n, x2n = np.empty(3), np.empty(3)
            M.observer_step(m, r._ti, r._tf, fwd, refl, np.zeros_like(r._buf), 2, gyro.copy(), pos.copy(), vel.copy(),
                            tau_prev / kt, tau_ft.copy(), np.zeros(3), x1n, x2n)
            hist = ([xo[0:3]] + [xo[9 + 3 * (j - 1):12 + 3 * (j - 1)] for j in range(1, D)])[:D]
            xo_new = np.concatenate([m[M.MO_OM:M.MO_OM + 3], m[M.MO_DOM:M.MO_DOM + 3], m[M.MO_BETA:M.MO_BETA + 3],
                                     *hist])
        om = x1n if use_om else np.zeros(3)
        dom = x2n if use_dom else np.zeros(3)
        # the lead enters as Omega + lead Omega_dot: cut separately from the other Omega_dot terms
        om = om + (lead * x2n if use_lead else 0.0)
        law = np.empty(2 * n + 4)
        advance_reference(r._ti, r._tf, ref, om, dom, wash, 0.0, dt, np.zeros_like(r._buf), law, 0.0, None, u, law=law_k)
        ddq, tau_ff = law[:n], law[n:2 * n]
        seen, seen_v = np.empty(n), np.empty(n)
        joint_observer.observe(obs, obs_gain, pos, vel, dt, False, seen, seen_v)
        ff = tau_ff + refl * ddq
        tau = np.empty(n)
        pid_step(ref[0] - seen, params, pid, dt, False, tau)
        tau = tau + ff
        joint_observer.predict_input(obs, ddq, ff, tau)
        if no:
            x1n, x2n = (a[0] * x1 + a[1] * x2 + b[0] * gyro, a[2] * x1 + a[3] * x2 + b[1] * gyro)  # the filter runs on
            return np.concatenate([x1n, x2n, ref[0], ref[1], pid.ravel(), obs[0:3].ravel(), xo_new, tau, tau,
                                   law[2 * n:2 * n + 3]])
        return np.concatenate([x1n, x2n, ref[0], ref[1], pid.ravel(), obs[0:3].ravel(), tau, law[2 * n:2 * n + 3]])

    return tick


def closed_loop(device, inertia_a, config, wheel_speeds_rad_s, params, *, q0=None, cutoff_hz=None,
                lead_s=None, paths=PATHS, observed=None, motion=None, mo=None) -> LoopModel:
    """The linearised loop (module docstring) of ``device`` rendering ``inertia_a`` with the
    bench's ``config`` (``loop_rate_hz``, ``sensing_delay_ms``, ``imu.dlpf_hz``, the encoder
    observer, ``omega_filter_hz`` unless ``cutoff_hz`` is given, the lead unless ``lead_s`` is),
    motor speeds ``wheel_speeds_rad_s (n,)`` (zero for a gimbal), PID ``params (5, n)`` in N m (kp,
    ki, kd, Tf, limit: the controller's ``pid.params``), gimbal angles ``q0`` (default home).

    ``motion``: ``(q_dot, Omega, Omega_dot)`` of a point of the motion (frozen time: the loop's
    tens of Hz against the hand's 0.4 Hz), with ``q0`` its angles and ``wheel_speeds_rad_s``
    ignored; default rest, the wheels at speed.

    ``mo``: the model observer's state array (:func:`igen_cli.control.model_observer.fresh`): its
    estimate replaces the rate filter's in the law, and the F/T's reading (the hand's torque,
    sampled at the tick) joins the measurements, so that the hand's motion reaches the controller
    directly too (``LoopModel.hand``'s sampled part)."""
    import control

    tree = device.tree
    n = tree.n_motors
    dt = 1.0 / float(config["loop_rate_hz"])
    refl = reflected_inertia(device)
    q0 = np.zeros(n) if q0 is None else np.asarray(q0, float)
    qd0 = np.asarray(wheel_speeds_rad_s, float)
    omega0, domega0 = np.zeros(3), np.zeros(3)
    if motion is not None:
        qd0, omega0, domega0 = (np.asarray(v, float) for v in motion)
    wheel = np.array([m in tree.wheels for m in tree.motors])
    if observed is None:
        observed = joint_observer.observed_motors(tree, config["encoder_observer"]["motors"])
    inv_inertia = joint_observer.free_inverse_inertia(mass_matrix(tree, np.zeros(n)), refl)
    obs_gain = joint_observer.gains(joint_observer.resolved_cutoff_hz(config["encoder_observer"]["cutoff_hz"]), dt)
    filt = RateFilter(default_cutoff(config) if cutoff_hz is None else cutoff_hz, dt)
    cfg = dict(config)
    if cutoff_hz is not None:
        cfg["omega_filter_hz"] = cutoff_hz
    spinning = bool(np.any(qd0[wheel] != 0.0)) if motion is None else bool(np.any(np.asarray(wheel_speeds_rad_s)))
    lead = omega_lead_s(filt, cfg, spinning=spinning) if lead_s is None else float(lead_s)   # as the bench's
    st = dlpf_setting(config["imu"]["dlpf_hz"])
    hand_inertia = float(np.trace(device.reference_inertia)) / 3
    # the nominal torques: eq. (6)-(7) at the point (the law renders I_a along it)
    r = FastRenderer(tree, inertia_a, threshold=None)
    lead_om = omega0 + lead * domega0 if "lead" in paths else omega0
    ddq0, tau_m0, tau_a0 = (np.asarray(v, float) for v in r.render_one(q0, lead_om, qd0, domega0)[:3])
    Ap, Bp, hand, C_hand = _plant(device, refl, q0, qd0, dt, st.tau_s, hand_inertia, omega0, tau_a0, tau_m0 + refl * ddq0)
    npz = Ap.shape[0]
    # the sensor chain: DLPF dead time (m whole steps + frac, interpolated as the simulated gyro does),
    # then the line: the newest sample at tick k was taken ceil(delay / dt) ticks before
    dead = st.dead_time_s / dt
    m = int(math.floor(dead + 1e-9))
    frac = max(dead - m, 0.0)
    line = int(math.ceil(float(config["sensing_delay_ms"]) * 1e-3 / dt - 1e-9))
    L = line + m + 1                                   # lp[k-1] .. lp[k-L] kept
    lp = slice(6 + 2 * n, 9 + 2 * n)
    nx = npz + 3 * L + 2 * n                           # plant, lp delay line, prev_pos, vel
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n))
    A[:npz, :npz], B[:npz] = Ap, Bp
    A[npz:npz + 3, lp] = np.eye(3)                     # the delay line shifts
    for j in range(1, L):
        A[npz + 3 * j:npz + 3 * j + 3, npz + 3 * (j - 1):npz + 3 * j] = np.eye(3)

    def lp_rows(age):      # the rows of lp[k - age] in the state
        C = np.zeros((3, nx))
        if age == 0:
            C[:, lp] = np.eye(3)
        else:
            C[:, npz + 3 * (age - 1):npz + 3 * age] = np.eye(3)
        return C

    Cg = (1 - frac) * lp_rows(line + m) + frac * lp_rows(line + m + 1)
    Cq = np.zeros((n, nx))
    Cq[:, 6:6 + n] = np.eye(n)
    ip, iv = npz + 3 * L, npz + 3 * L + n
    a_v = 1.0 - math.exp(-2 * np.pi * VELOCITY_OBSERVER_HZ * dt)
    Cv = np.zeros((n, nx))                              # this tick's drive speed (velocity observer)
    Cv[:, iv:iv + n] = (1 - a_v) * np.eye(n)
    Cv += a_v / dt * (Cq - np.eye(n, nx, ip))
    A[ip:ip + n] = Cq                                   # prev_pos <- q
    A[iv:iv + n] = Cv                                   # vel <- this tick's
    Cm = np.vstack([Cg, Cq, Cv])
    Dw = np.zeros((Cm.shape[0], 6))                     # the measurements' direct part of the hand's input
    if mo is not None:                                  # the F/T: the hand's torque at the tick
        Cft = np.zeros((3, nx))
        Cft[:, :npz] = C_hand[0:3, :npz]
        Cm = np.vstack([Cm, Cft])
        Dw = np.vstack([Dw, C_hand[0:3, npz + n:]])
    plant = control.ss(A, B, Cm, np.zeros((Cm.shape[0], n)), dt)
    # the controller, linearised around rest (wheels at speed, observer on them)
    tick = _controller_tick(device, inertia_a, np.asarray(params, float), observed, inv_inertia, obs_gain, refl,
                            filt, lead, dt, paths, mo)
    # a consistent nominal: the references and the observer one tick behind, so that after the
    # tick's step both are at the encoders' q0 (PID error zero; else the wheel's PID sits at its
    # clamp, w dt = 0.21 rad off at 2000 rpm, and its Jacobian is the clamp's)
    back = q0 - qd0 * dt
    tau0 = tau_m0 + refl * ddq0
    xo0 = ([] if mo is None else [omega0, domega0, np.zeros(3)]
           + [omega0] * int(mo[model_observer.MO_DELAY]) + [tau0])
    xc0 = np.concatenate([omega0, domega0, back, qd0, np.zeros(3 * n), back, qd0, ddq0, *xo0])
    u0 = np.concatenate([omega0, q0, qd0, *([] if mo is None else [tau_a0]), np.zeros(3)])   # measurements, u
    ncx = xc0.size
    J = _jacobian(tick, np.concatenate([xc0, u0]), np.full(ncx + u0.size, 1e-6))
    nm = u0.size - 3
    J, Jd = J[:ncx + n], J[ncx + n:]                         # tau_des's rows apart
    Ac, Bc, Cc, Dc = J[:ncx, :ncx], J[:ncx, ncx:ncx + nm], J[ncx:, :ncx], J[ncx:, ncx:ncx + nm]
    Bu, Du = J[:ncx, ncx + nm:], J[ncx:, ncx + nm:]
    ctrl = control.ss(Ac, Bc, Cc, Dc, dt)
    # closed: tau = Cc xc + Dc meas, meas = Cm x; the hand's input enters the plant's rows
    ncx = Ac.shape[0]
    Acl = np.block([[A + B @ Dc @ Cm, B @ Cc], [Bc @ Cm, Ac]])
    sel = np.eye(npz, nx + ncx)                          # the plant's own state
    tau_rows = np.hstack([Dc @ Cm, Cc])                 # tau from the closed loop's state
    Ccl = np.vstack([C_hand[:, :npz] @ sel + C_hand[:, npz:npz + n] @ tau_rows, sel[3:6]])
    Dcl = np.vstack([C_hand[:, npz + n:] + C_hand[:, npz:npz + n] @ Dc @ Dw, np.zeros((3, 6))])
    sampled = np.vstack([B @ Dc @ Dw, Bc @ Dw])         # the hand's input through the sampled F/T
    # the torque loop's correction u enters the tick (the references, the torque); its error
    # tau_des - tau_hand is read from the tick's tau_des rows and the hand's torque
    torque_in = np.vstack([B @ Du, Bu])
    torque_des = np.hstack([Jd[:, ncx:ncx + nm] @ Cm, Jd[:, :ncx]])
    # noise added to the measurements (gyro, encoders, drive speeds, F/T): the tick's torque takes it
    # through Dc, the controller's state through Bc; the hand feels the torque's part at once
    noise_in = np.vstack([B @ Dc, Bc])
    noise_out = C_hand[0:3, npz:npz + n] @ Dc
    return LoopModel(plant, ctrl, Acl, dt, hand + (sampled,), Ccl, Dcl, torque_in, torque_des, Ccl[0:3],
                     noise_in, noise_out)


def hand_input(model: LoopModel, f_hz) -> np.ndarray:
    """The closed loop's input matrix for the hand moving as ``exp(s t)``, ``s = j 2 pi f``:
    ``x[k+1] = A x[k] + G w exp(s t_k)``, ``G``'s plant rows ``int_0^dt exp(A_c (dt - r)) B_c exp(s
    r) dr = (exp(s dt) I - A_d) (s I - A_c)^-1 B_c`` (exact, ``A_d = exp(A_c dt)`` the plant's own
    discretisation). The hand is not a held signal: sampled as one (its input times the hold's
    ``(1 - z^-1) / s dt``), the stiff hand's ``K (theta_p - theta)`` reads the hold's lag as a torque,
    9 % of it at 0.2 Hz."""
    Ac, Bc, Ad = model.hand[:3]
    npz, m = Bc.shape
    s = 2j * np.pi * float(f_hz)
    G = np.zeros((model.A.shape[0], m), complex)
    G[:npz] = (np.exp(s * model.dt) * np.eye(npz) - Ad) @ np.linalg.solve(s * np.eye(npz) - Ac, Bc)
    if len(model.hand) > 3:        # the sampled F/T's reading of the hand's torque (the model observer)
        G += model.hand[3]
    return G


def _error_and_torque(model: LoopModel, inertia_a, f_hz) -> tuple:
    """``(E, T)``, each ``(F, 3, 3)``: at each of ``f_hz``, the hand's torque less eq. (7)'s
    ``I_a Omega_dot``, and eq. (7)'s, both per unit of the hand's rate ``Omega_p`` at ``f``
    (attitude ``Omega_p / (j 2 pi f)``), as the bench's judge weighs them (against the frame's true
    motion). At rest eq. (7) is ``I_a Omega_dot`` (``Omega x I_a Omega`` is second order)."""
    Ia = np.asarray(inertia_a, float)
    n = model.A.shape[0]
    E, T = [], []
    for f in np.atleast_1d(np.asarray(f_hz, float)):
        s = 2j * np.pi * f
        z = np.exp(s * model.dt)
        W = np.vstack([np.eye(3) / s, np.eye(3)])            # theta_p, Omega_p per unit Omega_p
        Y = model.C @ np.linalg.solve(z * np.eye(n) - model.A, hand_input(model, f) @ W) + model.D @ W
        T.append(Ia @ Y[3:6])
        E.append(Y[0:3] - T[-1])
    return np.array(E).reshape(-1, 3, 3), np.array(T).reshape(-1, 3, 3)


def error_matrices(model: LoopModel, inertia_a, f_hz) -> np.ndarray:
    """``R = E T^-1 (F, 3, 3)`` (:func:`_error_and_torque`): eq. (7)'s torque ``tau`` at ``f`` is
    rendered as ``(I + R) tau``."""
    E, T = _error_and_torque(model, inertia_a, f_hz)
    return E @ np.linalg.inv(T)


def rendering_error(model: LoopModel, inertia_a, f_hz, axis=None) -> np.ndarray:
    """The relative rendering error of the linearised loop at each of ``f_hz``: ``axis`` None: the
    largest singular value of :func:`error_matrices`' ``R`` (the worst direction); a 3-vector:
    ``|E u| / |T u|`` (:func:`_error_and_torque`) for the hand turning about ``u`` (an eq. 9
    motion)."""
    if axis is None:
        return np.array([np.linalg.svd(r, compute_uv=False)[0] for r in error_matrices(model, inertia_a, f_hz)])
    E, T = _error_and_torque(model, inertia_a, f_hz)
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([np.linalg.norm(e @ u) / np.linalg.norm(t @ u) for e, t in zip(E, T)])


class TorqueSpectrum(NamedTuple):
    """Eq. (7)'s torque along a run's motion as one-sided cross-spectral densities between its axes
    (``csd (F, 3, 3)`` in N^2 m^2 / Hz at ``f_hz``): what :func:`predicted_errors` weighs the loop's
    rendering error by, and the reference its noise is relative to."""

    f_hz: np.ndarray
    csd: np.ndarray


SPECTRUM_S = (10.0, 60.0)
""":func:`torque_spectrum` reads the run's duration of the motion, but at least the first (a short
run's few periods would give a coarse spectrum; a motion log shorter than that: all of it) and at
most the second (its spectrum, not its length)."""


def spectrum_samples(motion, duration_s, rate_hz) -> tuple:
    """``(t, Omega, Omega_dot)`` at ``rate_hz`` over the stretch of ``motion`` a run's spectra read:
    its first ``duration_s``, bounded by :data:`SPECTRUM_S` and the motion's own span (64 samples at
    least)."""
    span = float(getattr(motion, "t1", math.inf)) - float(getattr(motion, "t0", 0.0))
    length = min(max(float(duration_s), SPECTRUM_S[0]), SPECTRUM_S[1], span)
    t = np.arange(0.0, max(length, 64.0 / rate_hz), 1.0 / rate_hz)
    om, dom = (np.asarray(v, float) for v in motion(t))
    return t, om, dom


def torque_spectrum(inertia_a, motion, duration_s, rate_hz) -> TorqueSpectrum:
    """Eq. (7) at ``rate_hz`` along the first :data:`SPECTRUM_S`-bounded ``duration_s`` of
    ``motion`` (``motion(t) -> (Omega, Omega_dot)``, a scenario's), and its cross-spectral densities
    (Welch, segments of 8192 samples, ~8 s at 1 kHz; the whole stretch when shorter), scaled so that
    their integral is the torque's mean square (Welch's segments leave out part of a slow motion's
    power: a 0.4 Hz sine's 15 % in 4 s segments; the judge's reference is the rms itself)."""
    from scipy.signal import csd

    from ..model.rendering import desired_torque
    t, om, dom = spectrum_samples(motion, duration_s, rate_hz)
    tau = desired_torque(np.asarray(inertia_a, float), om, dom)
    seg = min(8192, t.size)
    f = None
    S = None
    for i in range(3):
        for j in range(i, 3):
            f, p = csd(tau[:, i], tau[:, j], fs=rate_hz, nperseg=seg)
            if S is None:
                S = np.zeros((f.size, 3, 3), complex)
            S[:, i, j] = p
            S[:, j, i] = np.conj(p)
    power = float(np.real(np.trace(S, axis1=1, axis2=2)).sum() * (f[1] - f[0]))
    if power > 0:
        S *= float(np.sum(tau * tau)) / tau.shape[0] / power
    return TorqueSpectrum(f, S)


NOISE_GRID_HZ = np.unique(np.concatenate([np.linspace(0.0, 5.0, 21)[1:], np.geomspace(5.0, 100.0, 40),
                                          np.linspace(100.0, 500.0, 81)]))
"""The frequencies :func:`noise_psd` evaluates and :func:`noise_rms` integrates over (1 kHz loop: up to Nyquist; scaled with the
loop's rate): dense where the loops' modes are, 5 Hz apart near Nyquist."""


def _response(model, G, D, f_hz, C=None):
    """``C (z I - A)^-1 G + D`` at each of ``f_hz`` (``z = exp(j 2 pi f dt)``): ``(F, rows, cols)``,
    in one batched solve."""
    A = model.A
    C = model.C[0:3] if C is None else C
    z = np.exp(2j * np.pi * np.asarray(f_hz, float) * model.dt)
    M = z[:, None, None] * np.eye(A.shape[0]) - A
    return C @ np.linalg.solve(M, np.broadcast_to(G, (z.size,) + G.shape)) + D


def noise_psd(model: LoopModel, sigmas) -> tuple:
    """``(f, p)``: the one-sided power spectral density per axis (N^2 m^2 / Hz) of the hand's torque
    that white noise of ``sigmas`` a tick on the measurements
    (:func:`igen_cli.control.sensors.measurement_noise`) makes, on :data:`NOISE_GRID_HZ` scaled to
    the loop's Nyquist: ``2 dt |H(f) diag(sigma)|_F^2 / 3``, ``H`` the closed loop from the
    measurements' noise to the hand's torque (:attr:`LoopModel.noise_in`, ``noise_out``)."""
    sig = np.asarray(sigmas, float)
    nyq = 0.5 / model.dt
    f = np.minimum(NOISE_GRID_HZ * (nyq / 500.0), nyq * 0.999)
    H = _response(model, model.noise_in * sig, model.noise_out * sig, f)
    return f, 2.0 * model.dt * np.sum(np.abs(H) ** 2, axis=(1, 2)) / 3.0


def noise_rms(model: LoopModel, sigmas, band_hz=None, psd=None) -> float:
    """The rms (per axis) of the hand's torque noise (:func:`noise_psd`, or ``psd`` already
    computed) over ``band_hz`` (default: up to Nyquist), the band's edges interpolated. Checked
    against the bench's full-band error (``tests/test_model_observer.py``)."""
    f, p = noise_psd(model, sigmas) if psd is None else psd
    if band_hz is not None:
        lo, hi = max(band_hz[0], f[0]), min(band_hz[1], f[-1])
        inside = (f > lo) & (f < hi)
        f, p = np.concatenate([[lo], f[inside], [hi]]), np.concatenate([[np.interp(lo, f, p)], p[inside],
                                                                         [np.interp(hi, f, p)]])
    return float(np.sqrt(max(np.trapezoid(p, f), 0.0)))


def predicted_errors(model: LoopModel, inertia_a, spectrum: TorqueSpectrum, sigmas, in_band_hz=5.0,
                     floor_Nm=1e-3, reading_sigma_Nm=0.0) -> tuple:
    """``(in band, full band)``: the bench's verdict figures (rms of the torque error over rms of eq.
    (7), below ``in_band_hz`` and over every frequency) as the linearised loop predicts them for a
    motion of ``spectrum``: its rendering error (:func:`error_matrices`: error power ``tr(R S R^H)``
    with ``S`` the motion's torque cross-spectrum) and the sensor noise it passes (:func:`noise_rms`),
    added in power, with ``reading_sigma_Nm`` a tick of white noise on the judge's own reading (the
    F/T's count, where the F/T judges: the worse judge counts), over eq. (7)'s rms in the band
    (floored at ``floor_Nm``, as the judge floors it). What it leaves out: the motion's own effect on
    the loop (it is linearised at rest), the drives' limits, the torque loop."""
    f, S = spectrum
    df = float(f[1] - f[0]) if f.size > 1 else 1.0
    keep = f > 0
    fk, Sk = f[keep], S[keep]
    fg = np.geomspace(max(fk[0], 0.05), 0.499 / model.dt, 48)
    Rg = error_matrices(model, inertia_a, fg)
    # R varies slowly in f: interpolated entry by entry onto the spectrum's bins
    R = np.empty((fk.size, 3, 3), complex)
    for a in range(3):
        for b in range(3):
            R[:, a, b] = np.interp(fk, fg, Rg[:, a, b].real) + 1j * np.interp(fk, fg, Rg[:, a, b].imag)
    err = np.real(np.einsum("fab,fbc,fdc->f", R, Sk, np.conj(R))) / 3.0     # per axis, tr(R S R^H) / 3
    ref = np.real(np.trace(Sk, axis1=1, axis2=2)) / 3.0
    inb = fk <= in_band_hz
    out = []
    nyq = 0.5 / model.dt
    psd = noise_psd(model, sigmas)                     # one solve for both bands
    for sel, band in ((inb, (0.0, in_band_hz)), (np.ones_like(inb), None)):
        ref2 = max(float(np.sum(ref[sel]) * df), floor_Nm ** 2)
        signal2 = float(np.sum(err[sel]) * df)
        reading2 = reading_sigma_Nm ** 2 * (min(in_band_hz, nyq) / nyq if band else 1.0)
        out.append(math.sqrt((signal2 + noise_rms(model, sigmas, band, psd) ** 2 + reading2) / ref2))
    return tuple(out)


def modes(model: LoopModel) -> list:
    """Every closed-loop mode of ``model`` (:class:`Mode`), the fastest-growing first."""
    z = np.linalg.eigvals(model.A)
    out = [Mode(float(np.log(max(abs(v), 1e-300)) / model.dt), float(abs(np.angle(v)) / (2 * np.pi * model.dt)),
                complex(v)) for v in z]
    return sorted(out, key=lambda m: -m.growth_per_s)


def dominant_mode(model: LoopModel, min_hz=1.0) -> Mode:
    """The fastest-growing (least damped) mode at ``min_hz`` or above: the rigid-body modes at rest
    (the wheel's angle, integrators of the PIDs) sit at DC."""
    return next(m for m in modes(model) if m.frequency_hz >= min_hz)


def loop_modes(model: LoopModel, min_hz=20.0, tol=1e-3) -> list:
    """The closed loop's modes at ``min_hz`` or above that the loop makes: those that are not (to
    ``tol`` in ``z``) an eigenvalue of the controller alone. Excluded so is the law's own nutation
    mode (:mod:`igen_cli.control.reference`: undamped by construction, 60-70 Hz for the DGG at 2000
    rpm), which the reference carries whether or not the gyro closes a loop."""
    zc = np.linalg.eigvals(np.asarray(model.controller.A))
    return [m for m in modes(model) if m.frequency_hz >= min_hz and m.z.imag >= 0
            and np.min(np.abs(zc - m.z)) > tol]


DECAY_MARGIN_PER_S = 20.0
"""The decay rate the rate filter's cut-off must leave the loop's least damped mode (1/s, at rest).
At rest the model agrees with the simulated bench within ~2/s (DGG, 2.5 I_t, hand still: at 2000
rpm the model's boundary is 52.4 Hz, the bench holds at 50 and grows at 52.5 Hz at +1/s, at 57.5 Hz
at +9/s against the model's +10/s; at 500 rpm 57.8 Hz against the bench's 55-60). The paper's
motion costs the bench 10-15/s more (DGG 2000 rpm 2.5 I_t, 20 s: 45 Hz, -15/s at rest, ``ok``;
47.5 Hz, -10/s, 27 % full-band error; 50 Hz, -4.6/s, rings at 72 Hz); 20/s covers that."""
LEAD_BAND_HZ = (0.2, 5.0)
"""The band :func:`design_lead` weighs: the hand's motions, up to the judge's in-band 5 Hz."""
LEAD_POINTS = 12
LEAD_MIN_GAIN = 0.10
"""The designed lead replaces the estimate's lag only where the model's in-band error falls by this
fraction or more: where the lead barely matters to the model (the prototype at rest, whose in-band
error is its nutation mode near 5 Hz) its flat minimum says nothing."""
CUTOFF_CHOICES_HZ = (50.0, 47.5, 45.0, 42.5, 40.0, 37.5, 35.0, 32.5, 30.0, 27.5, 25.0)
"""The cut-offs :func:`choose_cutoff` tries at 500 Hz and faster, the default's (50 Hz: the least
lag) first; a slower loop tries them scaled by :func:`cutoff_choices`."""
MAX_CUTOFF_FRACTION = 0.1
"""Highest rate-filter cut-off as a fraction of the loop rate (a fifth of Nyquist): 50 Hz up to
500 Hz loops; at a 10 Hz loop the fixed 50 Hz was ten times Nyquist (the filter passed everything
the sampling folds)."""
LOOP_MODE_MIN_FRACTION = 0.4
""":func:`loop_modes`' lower edge as a fraction of the highest cut-off tried (20 Hz at 50 Hz): the
gyro loop's modes sit near the cut-off; below, the rigid-body modes at rest (integrators, a
wheel's angle) are not the filter's to damp."""


def cutoff_choices(loop_rate_hz) -> tuple:
    """:data:`CUTOFF_CHOICES_HZ`, scaled down so that the highest is at most
    :data:`MAX_CUTOFF_FRACTION` of ``loop_rate_hz`` (unchanged from 500 Hz up)."""
    scale = min(1.0, MAX_CUTOFF_FRACTION * float(loop_rate_hz) / CUTOFF_CHOICES_HZ[0])
    return tuple(c * scale for c in CUTOFF_CHOICES_HZ)


def loop_mode_min_hz(dt) -> float:
    """The lower edge of the modes the rate filter is judged by at loop period ``dt``: 20 Hz from
    500 Hz up, scaled with :func:`cutoff_choices` below."""
    return LOOP_MODE_MIN_FRACTION * cutoff_choices(1.0 / dt)[0]


def in_band_error(model: LoopModel, inertia_a, band_hz=LEAD_BAND_HZ, points=LEAD_POINTS) -> float:
    """The rms over ``points`` log-spaced frequencies of ``band_hz`` (each octave weighed alike) of
    :func:`rendering_error`: one figure for the in-band rendering error of the linearised loop."""
    f = np.geomspace(band_hz[0], band_hz[1], points)
    return float(np.sqrt(np.mean(rendering_error(model, inertia_a, f) ** 2)))


def design_lead(device, inertia_a, config, wheel_speeds_rad_s, params, cutoff_hz, *, q0=None) -> tuple:
    """``(lead_s, report)``: the Omega lead of a run at rate-filter cut-off ``cutoff_hz``.

    ``bench.omega_lead_ms`` when set, and none without wheel momentum
    (:func:`~igen_cli.control.estimator.omega_lead_s`). Else the lead that minimises the linearised
    loop's in-band rendering error (:func:`in_band_error`), searched over ``[0, 2 lag]`` around the
    estimate's lag (:func:`~igen_cli.control.estimator.estimate_lag_s`), kept only where it lowers
    that error by :data:`LEAD_MIN_GAIN` or more and the loop is stable (a frequency response of an
    unstable loop means nothing); else the lag, and the report says why.

    Why not the lag itself: the lag says how old the estimate is, but the loop does not turn the
    law's output into torque on the frame at the tick's own instant. The gyroscopic cancellation is
    ``|h| / I_a`` times as sensitive to the lead's error as the rendering to its size (DGG at 2000
    rpm and 0.5 I_t: 1 ms of lead error is ~6 % of the rendered torque), and the loop's own timing
    (the references advanced over the tick, the drives' hold, the PIDs and observers) shifts the
    best lead by 0.8-0.95 ms at 1 kHz: on the simulated bench (DGG 2000 rpm 0.5 I_t, 20 s of the
    paper's motion: 8.4 % in band at the 6.9 ms lag, 3.0 % at 6.0 ms; DGG 1000 rpm 0.5 and 2000 rpm
    1 I_t: best near 6.0 ms as well) and in this model (best 6.05, 6.10 and 5.98 ms), whatever the
    line delay, the DLPF or the cut-off; it changes with the loop rate (0.41 ms at 2 kHz), so it
    is designed, not a constant (docs/explanation/estimation.md)."""
    from scipy.optimize import minimize_scalar

    dt = 1.0 / float(config["loop_rate_hz"])
    filt = RateFilter(cutoff_hz, dt)
    cfg = {**config, "omega_filter_hz": cutoff_hz}
    wheel = np.array([m in device.tree.wheels for m in device.tree.motors])
    spinning = bool(np.any(np.asarray(wheel_speeds_rad_s)[wheel] != 0.0))
    if config.get("omega_lead_ms") is not None:
        return omega_lead_s(filt, cfg, spinning), {"lead": "set in bench.omega_lead_ms"}
    if not spinning:
        return 0.0, {"lead": "none: the wheels do not spin (igen_cli.control.estimator.omega_lead_s)"}
    lag = estimate_lag_s(filt, cfg)

    def model(lead):
        return closed_loop(device, inertia_a, config, wheel_speeds_rad_s, params, q0=q0, cutoff_hz=cutoff_hz,
                           lead_s=lead)

    report = {"estimate_lag_ms": lag * 1e3, "band_hz": list(LEAD_BAND_HZ)}
    at_lag_model = model(lag)
    if least_damped(at_lag_model).growth_per_s >= 0.0:
        return lag, {**report, "lead": "the estimate's lag: the loop is unstable at this cut-off, no design"}
    best = minimize_scalar(lambda lead: in_band_error(model(lead), inertia_a), bounds=(0.0, max(2 * lag, 1e-3)),
                           method="bounded", options={"xatol": 1e-5})
    at_lag = in_band_error(at_lag_model, inertia_a)
    report.update(model_best_lead_ms=float(best.x) * 1e3, model_in_band_error_at_lag=at_lag,
                  model_in_band_error_at_best=float(best.fun))
    if best.fun > (1 - LEAD_MIN_GAIN) * at_lag:
        return lag, {**report, "lead": f"the estimate's lag: the model's best lead lowers its in-band error by "
                                       f"less than {LEAD_MIN_GAIN:.0%}"}
    if least_damped(model(float(best.x))).growth_per_s >= 0.0:
        return lag, {**report, "lead": "the estimate's lag: the model's best lead leaves the loop unstable"}
    return float(best.x), {**report, "lead": "designed: least in-band error of the linearised loop"}


def least_damped(model: LoopModel) -> Mode:
    """The least damped of :func:`loop_modes` at :func:`loop_mode_min_hz` and up (growth ``-inf``
    and frequency NaN where the loop makes none: reported as such, never as a decay rate)."""
    ms = loop_modes(model, min_hz=loop_mode_min_hz(model.dt))
    return ms[0] if ms else Mode(-np.inf, math.nan, 0j)


def choose_cutoff(device, inertia_a, config, wheel_speeds_rad_s, params, *, q0=None, margin=DECAY_MARGIN_PER_S,
                  choices=None) -> tuple:
    """``(cutoff_hz, report)``: the highest of ``choices`` whose linearised loop (:func:`closed_loop`
    at rest, with the lead :func:`design_lead` gives it) decays at ``margin`` per second or faster;
    the most damped one when none does (the report says so; ties go to the higher cut-off).
    ``choices`` default: the one set in ``bench.omega_filter_hz`` (its margin reported the same
    way), else :func:`cutoff_choices` (:data:`CUTOFF_CHOICES_HZ`, below a tenth of the loop rate). ``report``: who chose (``chosen by``), per cut-off tried
    its lead and the least damped loop mode's growth (1/s) and frequency; the chosen one's, with
    ``lead_s`` and ``lead`` (the design's report)."""
    fixed = config.get("omega_filter_hz")
    by = "igen_cli.control.rate_loop.choose_cutoff"
    if choices is None:
        choices, by = ((cutoff_choices(config["loop_rate_hz"]), by) if fixed is None
                       else ((float(fixed),), "bench.omega_filter_hz (its margin checked)"))
    tried = []
    for c in choices:
        lead, why = design_lead(device, inertia_a, config, wheel_speeds_rad_s, params, c, q0=q0)
        m = least_damped(closed_loop(device, inertia_a, config, wheel_speeds_rad_s, params, q0=q0, cutoff_hz=c,
                                     lead_s=lead))
        tried.append({"cutoff_hz": c, "lead_ms": lead * 1e3, "growth_per_s": m.growth_per_s,
                      "frequency_hz": m.frequency_hz, "_lead": (lead, why)})
        if m.growth_per_s <= -margin:
            return c, _report(by, margin, True, tried, tried[-1])
    best = min(tried, key=lambda r: round(r["growth_per_s"], 6))      # ties (to 1e-6/s): the first, higher
    return best["cutoff_hz"], _report(by, margin, False, tried, best)


def _report(by, margin, met, tried, chosen):
    lead, why = chosen["_lead"]
    return {"chosen by": by, "margin_per_s": margin, "met": met, "growth_per_s": chosen["growth_per_s"],
            "frequency_hz": chosen["frequency_hz"], "lead_s": lead, "lead": why,
            "tried": [{k: v for k, v in r.items() if k != "_lead"} for r in tried]}
