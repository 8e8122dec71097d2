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
(friction, torque-constant error: tracked within ~1 / f_c^2). Unset in the ``bench:`` section, a
run designs it (:func:`design_cutoff`: 1, 2 or 4 Hz, the lowest predicted verdict): the DGG, whose
wheel carries little of the rendered torque, takes 1-2 Hz; the flywheel concept, whose wheels carry
all of it, 4 Hz. Only the wheels by default: a gimbal's free inertia changes as the gimbals turn
(the DGG), and its counts are fine already (observing them too at 1 Hz: DGG 2000 rpm x0.5 13.2 %
full band, against 11.0 % for the wheel alone).

The observer runs inside the bench's per-tick kernel (:func:`igen_cli.bench.controller._feedback`),
which calls :func:`observe` before the PIDs and :func:`predict_input` after the torque is known.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.jitcache import njit

_JIT = dict(cache=True, error_model="numpy", nogil=True)

ROWS = 5
"""Rows of the observer's state array: ``q_hat, v_hat, a_pred, active (1/0), 1 / J_free``."""


def observed_motors(tree, setting) -> np.ndarray:
    """Per motor, whether ``bench.encoder_observer.motors`` (``wheels``, ``all``, ``none``) observes it."""
    wheel = np.array([m in tree.wheels for m in tree.motors], bool)
    return {"wheels": wheel, "all": np.ones(wheel.size, bool), "none": np.zeros(wheel.size, bool)}[setting]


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


# --------------------------------------------------------------------------------------------------
# the cut-off, designed per run (bench.encoder_observer.cutoff_hz unset)

CUTOFF_CHOICES_HZ = (1.0, 2.0, 4.0)
"""The cut-offs a run chooses from where ``bench.encoder_observer.cutoff_hz`` is unset. 4 Hz was
the fixed default (measured on the flywheel concept at 500 rpm and the DGG at 1000 rpm); 1 Hz the
lowest measured on the bench against model error (the drives' torque 15 % off either way, wheel
friction 9 mN m at 2000 rpm: no in-band cost on the DGG)."""
NOMINAL_CUTOFF_HZ = CUTOFF_CHOICES_HZ[-1]
"""The cut-off where nothing is designed (no observed motor spins, not rendering), and the cut-off
``igen tune``'s loop design assumes when the section sets none (it designs the PIDs the bench's
choice depends on)."""


MODEL_ERROR_RATE_HZ = 200.0
"""The rate :func:`model_error_cost`'s motion is sampled at (its band ends at 5 Hz)."""
SCORE_TIE = 0.05
"""Scores this close (relative) to the lowest are a tie, which the higher cut-off wins."""


_DESIGNS: dict = {}
""":func:`design_cutoff`'s results by their inputs (three linearised loops, ~0.2 s: a process's runs
of one point design once, as :data:`igen_cli.control.model_observer._DESIGNS`)."""


def resolved_cutoff_hz(setting) -> float:
    """The number a ``cutoff_hz`` setting stands for before a run designs it: unset (None) ->
    :data:`NOMINAL_CUTOFF_HZ`."""
    return NOMINAL_CUTOFF_HZ if setting is None else float(setting)


def model_error_cost(device, inertia_a, wheel_speeds_rad_s, observed, samples, cutoffs_hz, dt, band_hz,
                     floor_Nm) -> np.ndarray:
    """Per cut-off: the in-band torque error a relative error of one in the observed drives' torque
    leaves uncorrected, over eq. (7)'s in-band rms (floored at ``floor_Nm``, as the verdict floors it),
    along ``samples``: ``(t, Omega, Omega_dot)`` of the run's motion on a uniform grid
    (:func:`~igen_cli.control.rate_loop.spectrum_samples` at :data:`MODEL_ERROR_RATE_HZ`).

    An observed motor's PID sees the model's prediction above the cut-off, so an error ``eps`` in
    the torque its drive delivers is corrected only by the observer's correction ``O`` and passes
    as ``eps (1 - O(f)) tau_k(f)`` (:func:`noise_response` is ``O``), with ``tau_k`` the motor's
    torque from eq. (6) along the run's motion (the device's gimbals held at home, the wheels at
    the run's speeds: the flywheels' gyroscopic cancellation ``Omega x h`` included). This is the
    error the linearised loop does not show (it renders about rest, where ``tau_k`` is first order
    in the motion): the flywheel concept at 500 rpm x0.5, whose wheels carry 7.9 times eq. (7)'s
    torque to cancel the device's own inertia and ``Omega x h``, rendered 11.9 % in band at 1 Hz
    and 3.8 % at 4 Hz with the drives 15 % short (0.9 / 1.1 % nominal); this cost is 1.09 and 0.08
    per unit ``eps``."""
    from ..model.compiled.renderer import FastRenderer
    from ..model.rendering import desired_torque

    t, om, dom = samples
    n = device.tree.n_motors
    q = np.zeros((t.size, n))
    qd = np.tile(np.asarray(wheel_speeds_rad_s, float), (t.size, 1))
    tau_m = FastRenderer(device.tree, inertia_a, threshold=None).render_batch(q, om, qd, dom)[1]
    f = np.fft.rfftfreq(t.size, t[1] - t[0])
    band = (f > 0) & (f <= band_hz)
    ref = max(float(np.sqrt(2 * np.sum(np.abs(np.fft.rfft(desired_torque(inertia_a, om, dom), axis=0)[band]) ** 2))
                    / t.size), floor_Nm)
    T = np.fft.rfft(tau_m[:, np.asarray(observed, bool)], axis=0)[band]
    out = []
    for c in cutoffs_hz:
        passed = np.abs(1.0 - noise_response(c, dt, f[band]))[:, None] * np.abs(T)
        out.append(float(np.sqrt(2 * np.sum(passed ** 2)) / t.size) / ref)
    return np.array(out)


def design_cutoff(device, inertia_a, config, wheel_speeds_rad_s, params, motion, duration_s, observed, lead_s=None):
    """``(cut-off, report)``: the observer's cut-off for a run, from :data:`CUTOFF_CHOICES_HZ`.

    The trade (module docstring): a lower cut-off passes less of the counts' quantization to the
    PIDs (noise above the band, the full-band error), a higher one corrects more of what the model
    does not know (the in-band error). Both are weighed as the bench's verdict judges them:

    * the noise and the rendering: the linearised loop through the gyro
      (:func:`igen_cli.control.rate_loop.closed_loop`, which runs this observer, with the run's
      rate filter ``config["omega_filter_hz"]`` and Omega lead ``lead_s``) along the run's motion
      (:func:`~igen_cli.control.rate_loop.predicted_errors`, the quantization as white noise:
      :func:`~igen_cli.control.sensors.measurement_noise`);
    * the model error: the drives' torque off by the shortfall igen tune designs the PIDs for
      (:data:`~igen_cli.control.loop_design.FEEDFORWARD_SHORTFALL`), through
      :func:`model_error_cost`, added in power to both bands.

    Score: ``hypot(in band / tolerance, full band / tolerance)``; the lowest wins, and of scores
    within :data:`SCORE_TIE` of it the highest cut-off (it corrects more of what neither model knows).
    A cut-off whose loop grows (its least damped mode, faster than the nominal cut-off's) is no
    candidate; none finite: the nominal. The loop is the rate filter's: where the run then takes
    the model observer (``bench.estimator``), the cut-off was designed with the filter's estimate,
    an approximation (the observer only changes how Omega is estimated, not the motors' loops).
    Measured on the simulated bench (20 s, seed 0, in band / full band): the DGG at 2000 rpm x0.5
    4 Hz 1.8 / 20.5 %, 1 Hz 1.6 / 11.0 % (designed: 1 Hz); the flywheel concept at 500 rpm x0.5
    4 Hz 0.9 / 6.1 %, 1 Hz 1.1 / 5.2 % but 11.9 % in band with the drives 15 % short (designed: 4 Hz)."""
    import copy

    from .loop_design import FEEDFORWARD_SHORTFALL
    from .model_observer import GROWTH_TOLERANCE_PER_S, design_key, verdict_tolerances
    from .rate_loop import closed_loop, least_damped, predicted_errors, spectrum_samples, torque_spectrum
    from .sensors import measurement_noise

    dt = 1.0 / float(config["loop_rate_hz"])
    spectrum = torque_spectrum(inertia_a, motion, duration_s, 1.0 / dt)
    observed = np.asarray(observed, bool)
    # the key: what the loop model reads, and the motion itself (model_error_cost reads Omega)
    samples = spectrum_samples(motion, duration_s, MODEL_ERROR_RATE_HZ)
    key = design_key(device, inertia_a, config, wheel_speeds_rad_s, params, -1.0 if lead_s is None else lead_s,
                     CUTOFF_CHOICES_HZ, tuple(observed.tolist()), tuple(spectrum) + samples)
    if key in _DESIGNS:
        return copy.deepcopy(_DESIGNS[key])
    tol_in, tol_full, band_hz, floor = verdict_tolerances(config)
    sigmas = measurement_noise(device, config, False)
    model_error = FEEDFORWARD_SHORTFALL * model_error_cost(device, inertia_a, wheel_speeds_rad_s, observed, samples,
                                                           CUTOFF_CHOICES_HZ, dt, band_hz, floor)
    tried = []
    for c, e_model in zip(CUTOFF_CHOICES_HZ, model_error):
        cfg = {**config, "encoder_observer": {**config["encoder_observer"], "cutoff_hz": c}}
        model = closed_loop(device, inertia_a, cfg, wheel_speeds_rad_s, params, observed=observed, lead_s=lead_s)
        e_in, e_full = predicted_errors(model, inertia_a, spectrum, sigmas, band_hz, floor)
        e_in, e_full = math.hypot(e_in, e_model), math.hypot(e_full, e_model)
        score = math.hypot(e_in / tol_in, e_full / tol_full)
        tried.append({"cutoff_hz": c, "score": score if math.isfinite(score) else math.inf,
                      "predicted_in_band_error": e_in, "predicted_full_band_error": e_full,
                      "of_which_model_error": float(e_model),
                      "least_damped_growth_per_s": float(least_damped(model).growth_per_s)})
    # a cut-off whose loop grows (faster than the nominal's, the loop the rate filter was chosen
    # on) is no candidate: the verdict figures of a frequency response say nothing of growth
    nominal = next(r for r in tried if r["cutoff_hz"] == NOMINAL_CUTOFF_HZ)
    allowed = max(nominal["least_damped_growth_per_s"], 0.0) + GROWTH_TOLERANCE_PER_S
    for r in tried:
        if not r["least_damped_growth_per_s"] <= allowed:
            r["score"] = math.inf
    low = min(r["score"] for r in tried)
    best = ([r for r in tried if r["score"] <= low * (1.0 + SCORE_TIE)][-1] if math.isfinite(low) else nominal)
    if len(_DESIGNS) >= 256:
        _DESIGNS.clear()
    _DESIGNS[key] = best["cutoff_hz"], {
        "chosen_by": "designed: the lowest predicted verdict score, ties to the higher cut-off "
                     "(igen_cli.control.joint_observer.design_cutoff)",
        "model_error": f"the drives' torque {FEEDFORWARD_SHORTFALL:.0%} off", "tried": tried}
    return copy.deepcopy(_DESIGNS[key])


def cutoff_for_run(device, inertia_a, config, wheel_speeds_rad_s, params, observed, motion, duration_s,
                   rendering=True, lead_s=None):
    """``(cut-off, report)`` of a bench run: the section's number, else :func:`design_cutoff` where
    an observed motor spins and the run renders, else :data:`NOMINAL_CUTOFF_HZ` (a wheel at rest
    moves a count now and then: its error is no white noise to weigh)."""
    setting = config["encoder_observer"]["cutoff_hz"]
    if setting is not None:
        return float(setting), {"chosen_by": "bench.encoder_observer.cutoff_hz"}
    spinning = np.asarray(observed, bool) & (np.asarray(wheel_speeds_rad_s, float) != 0.0)
    if not rendering or not spinning.any():
        why = "not rendering" if not rendering else "no observed motor spins"
        return NOMINAL_CUTOFF_HZ, {"chosen_by": f"{NOMINAL_CUTOFF_HZ:g} Hz: {why}"}
    return design_cutoff(device, inertia_a, config, wheel_speeds_rad_s, params, motion, duration_s, observed, lead_s)
