"""The model against a measured bench log, offline (paper, section IV-C and Fig. 7; issue 13).

The paper's preliminary validation compares, on the prototype, the torque the model predicts from the
IMU and the encoders (eq. 5) with the torque the two Mini40 sensors measure. The live loop can only
compute eq. 5 causally, from its 50 Hz state-variable filter (4.5 ms late). Offline the whole log is
known, so the states are reconstructed *without phase lag*:

* **Omega** = ``R_imu^T (gyro - bias)``, advanced by the sensing delay (the serial line plus the
  DLPF's group delay, ``delay_s``) by interpolation; ``bias`` is the mean gyro over the calibration
  phase (phase 0, the device at rest); ``R_imu`` the IMU alignment (identity unless calibrated);
* **q** = the encoder angles (the drives' velocity columns are not used: their observer lags);
* each signal goes through a zero-phase 4th-order Butterworth low-pass at ``state_cutoff_hz``
  (:data:`STATE_CUTOFF_HZ` = 80 Hz: well above the motions and the hand's 15 Hz resonance;
  ``scipy.signal.sosfiltfilt``, so no delay), then Savitzky-Golay derivatives (cubic, a
  :data:`SAVGOL_WINDOW_S` = 21 ms window) give ``dOmega/dt``, ``q_dot`` and ``q_ddot``;
* the F/T torque (corrected as ``(tau_ft - offset) / scale``) and the drives' torques go through the
  states' two filters too (so a term linear in the states sees exactly the filter the measurement
  does: the Savitzky-Golay window alone attenuates 15 Hz by ~1 %), and the model torque and the
  measured ones are then all low-passed at ``cutoff_hz`` (:data:`CUTOFF_HZ` = 20 Hz, the same zero-phase filter on both
  sides): eq. (5) is nonlinear in the states, so filtering the states hard (at 20 Hz) and comparing
  with the F/T filtered once is not the same filter on both sides (measured on a simulated video
  run: 3.8 % relative error from that mismatch alone; states at 80 Hz and both torques at 20 Hz:
  0.34 %).

Eq. (5) is then the model's own inverse dynamics (``FastRenderer.inverse_dynamics_batch``, the
compiled twin of ``dynamics.inverse_dynamics``) at the reconstructed states; its motor rows (eq. 6,
plus the drive train's reflected inertia and the friction of the device file) are compared with the
drives' torque ``Kt ratio eff * current`` (the logged current advanced by half a loop period: a row
logs the current the drive held since the previous tick's command; left as is, that 0.5 ms lag
reads as ~0.5 mN m of spurious friction on the prototype's gimbals). Errors are reported over the run phase (phase 2), per axis
and overall, as rms and relative rms, at the full reconstruction band (``raw``) and in the motion band
0.5-5 Hz (``band``, a zero-phase band-pass of both sides), with the prescribed eq. (7) torque beside.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, savgol_filter, sosfiltfilt, welch

from ..device import drive_torque_constants, reflected_inertia  # noqa: F401 (identify takes them from here)
from ..errors import IgenValueError
from ..model.fast import FastRenderer

CUTOFF_HZ = 20.0
STATE_CUTOFF_HZ = 80.0
SAVGOL_WINDOW_S = 0.021
BAND_HZ = (0.5, 5.0)
EDGE_S = 0.05
"""Samples this close to the end of the log are left out of the errors (the filters' end effects)."""

REQUIRED_COLUMNS = ("t", "phase", "gyro_x", "gyro_y", "gyro_z", "tau_ft_x", "tau_ft_y", "tau_ft_z")


def _rms(x, axis=None):
    x = np.asarray(x, float)
    return np.sqrt(np.mean(np.square(x), axis=axis)) if x.size else np.nan


@dataclass
class Measured:
    """A log's states reconstructed offline, every signal low-passed without phase lag, SI units.

    ``gyro_f``/``dgyro_f``: the bias-free gyro and its derivative in IMU axes, not yet rotated nor
    advanced (the identification varies the alignment and the delay on them)."""

    t: np.ndarray
    phase: np.ndarray
    rate_hz: float
    gyro_f: np.ndarray
    dgyro_f: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau_ft_f: np.ndarray
    tau_des: np.ndarray
    tau_drive: np.ndarray | None
    bias: np.ndarray
    cutoff_hz: float
    state_cutoff_hz: float
    window: int
    run: np.ndarray = field(repr=False, default=None)

    def lowpass(self, x):
        """The comparison filter (zero-phase Butterworth at ``cutoff_hz``)."""
        return _lowpass(x, self.rate_hz, self.cutoff_hz)

    def omega(self, delay_s, R_imu=None):
        """``(Omega, dOmega/dt)`` in frame axes: the gyro advanced by ``delay_s`` and rotated by
        ``R_imu^T`` (a constant rotation commutes with the filters)."""
        w = _shift(self.t, self.gyro_f, delay_s)
        dw = _shift(self.t, self.dgyro_f, delay_s)
        if R_imu is not None:
            w, dw = w @ R_imu, dw @ R_imu          # rows: (R^T x)^T = x^T R
        return w, dw


def _shift(t, x, d):
    """``x(t + d)`` by linear interpolation (held at the ends)."""
    if d == 0:
        return x
    return np.column_stack([np.interp(t + d, t, x[:, k]) for k in range(x.shape[1])])


def _lowpass(x, rate, cutoff):
    sos = butter(4, cutoff, fs=rate, output="sos")
    return sosfiltfilt(sos, x, axis=0)


def _bandpass(x, rate, band=BAND_HZ):
    sos = butter(2, band, btype="bandpass", fs=rate, output="sos")
    return sosfiltfilt(sos, x, axis=0)


def reconstruct(cols: dict, device, *, cutoff_hz=CUTOFF_HZ, state_cutoff_hz=STATE_CUTOFF_HZ,
                imperfections=None) -> Measured:
    """Zero-phase states of a bench log for ``device``.

    Parameters
    ----------
    cols : dict of str to numpy.ndarray
        The log by column (``igen run``'s names: ``t``, ``phase``, ``gyro_x``..., ``tau_ft_x``...,
        ``q1``...).
    device : igen_cli.device.Device
        The model the log is compared with.
    cutoff_hz, state_cutoff_hz : float, optional
        Low-pass cut-offs [Hz] of the compared torques and of the states.
    imperfections : Imperfections, optional
        The ``bench:`` section's F/T offset and scale, removed from the measured torque.

    Returns
    -------
    Measured
        The bias-free gyro and its derivative, q, q_dot (``dq``), q_ddot (``ddq``) and the F/T
        torque, low-passed without phase lag.

    Raises
    ------
    igen_cli.errors.IgenValueError
        A log without the needed columns, too short, not increasing in time, or a cut-off above
        0.4 x its rate.
    """
    missing = [c for c in REQUIRED_COLUMNS if c not in cols]
    n = device.tree.n_motors
    missing += [f"q{k}" for k in range(1, n + 1) if f"q{k}" not in cols]
    if missing:
        raise IgenValueError(f"the log lacks the column(s) {', '.join(missing)} (igen run's log names; "
                        f"device {device.name} has {n} motors)")
    t = np.asarray(cols["t"], float)
    if t.size < 200:
        raise IgenValueError(f"the log has {t.size} samples: too short to validate (at least 200)")
    dt = np.diff(t)
    if not (np.all(np.isfinite(t)) and np.all(dt > 0)):
        raise IgenValueError("the log's time column is not strictly increasing")
    rate = 1.0 / float(np.median(dt))
    state_cutoff_hz = min(state_cutoff_hz, 0.4 * rate)
    if not 0 < cutoff_hz < 0.4 * rate:
        raise IgenValueError(f"cut-off {cutoff_hz:g} Hz: must be positive and below 0.4 x the log's rate ({rate:g} Hz)")
    phase = np.asarray(cols["phase"], float)
    run = phase == 2
    if run.sum() < 100:
        raise IgenValueError("the log has fewer than 100 samples in the run phase (phase 2)")
    imp = imperfections
    gyro = np.column_stack([cols[f"gyro_{a}"] for a in "xyz"]).astype(float)
    calib = phase == 0
    if "imu_seq" in cols:                       # rows before the first IMU sample hold zeros
        calib &= np.asarray(cols["imu_seq"]) >= 0
    bias = gyro[calib].mean(axis=0) if calib.sum() >= 10 else np.zeros(3)
    window = max(5, int(round(SAVGOL_WINDOW_S * rate)) | 1)
    d = 1.0 / rate

    def smooth(x):
        xf = _lowpass(x, rate, state_cutoff_hz)
        return (savgol_filter(xf, window, 3, axis=0), savgol_filter(xf, window, 3, deriv=1, delta=d, axis=0),
                savgol_filter(xf, window, 3, deriv=2, delta=d, axis=0))

    g, dg, _ = smooth(gyro - bias)
    q, dq, ddq = smooth(np.column_stack([cols[f"q{k}"] for k in range(1, n + 1)]).astype(float))
    ft = np.column_stack([cols[f"tau_ft_{a}"] for a in "xyz"]).astype(float)
    if imp is not None:
        ft = (ft - imp.ft_offset_Nm) / imp.ft_scale
    ft_f = _lowpass(smooth(ft)[0], rate, cutoff_hz)     # the states' filters, then the comparison filter
    des = (np.column_stack([cols[f"tau_des_{a}"] for a in "xyz"]).astype(float)
           if all(f"tau_des_{a}" in cols for a in "xyz") else np.zeros_like(ft))
    tau_drive = None
    if all(f"i{k}" in cols for k in range(1, n + 1)):
        cur = np.column_stack([cols[f"i{k}"] for k in range(1, n + 1)]).astype(float)
        # the current a row logs is the one the drive held over the period before it (the command
        # of the previous tick): centred half a period earlier than the row's encoders
        cur = _shift(t, cur, 0.5 / rate)
        tau_drive = _lowpass(smooth(cur * drive_torque_constants(device))[0], rate, cutoff_hz)
    keep = run & (t <= t[-1] - EDGE_S)
    return Measured(t, phase, rate, g, dg, q, dq, ddq, ft_f, des, tau_drive, bias, cutoff_hz, state_cutoff_hz,
                    window, keep)


def model_torque(tree, m: Measured, delay_s, R_imu=None, filtered=True):
    """Eq. (5)-(6) at the reconstructed states over the whole log.

    Parameters
    ----------
    tree : igen_cli.model.tree.RigidBodyTree
        The model.
    m : Measured
        States from :func:`reconstruct`.
    delay_s : float
        The sensing delay to remove [s].
    R_imu : numpy.ndarray, shape (3, 3), optional
        The IMU's alignment.
    filtered : bool, optional
        Low-pass at the comparison cut-off, as the measured torques are.

    Returns
    -------
    numpy.ndarray, shape (N, 3 + n)
        The user's torque (eq. 5) then the motor torques (eq. 6) [N m].
    """
    w, dw = m.omega(delay_s, R_imu)
    fr = FastRenderer(tree, np.eye(3), threshold=None)
    tau = fr.inverse_dynamics_batch(m.q, w, m.dq, dw, m.ddq)
    return m.lowpass(tau) if filtered else tau


def _errors(err, ref, rate):
    """Per axis and overall rms and relative rms, at the reconstruction band and in the motion band."""
    out = {}
    for label, e, r in (("raw", err, ref), ("band", _bandpass(err, rate), _bandpass(ref, rate))):
        out[label] = {"rms_error_Nm": float(_rms(e)), "rms_reference_Nm": float(_rms(r)),
                      "relative_rms_error": float(_rms(e) / max(_rms(r), 1e-15)),
                      "per_axis_rms_error_Nm": _rms(e, axis=0).tolist(),
                      "per_axis_rms_reference_Nm": _rms(r, axis=0).tolist(),
                      "per_axis_relative_rms_error": (_rms(e, axis=0) / np.maximum(_rms(r, axis=0), 1e-15)).tolist()}
    return out


@dataclass
class Validation:
    """The comparison of one log with one device model (named arrays over the run phase)."""

    device: object
    t: np.ndarray
    tau_measured: np.ndarray
    tau_model: np.ndarray
    tau_prescribed: np.ndarray
    tau_drive: np.ndarray | None
    tau_motor_model: np.ndarray | None
    spectrum_hz: np.ndarray
    error_psd: np.ndarray
    summary: dict

    @property
    def relative_error(self):
        return self.summary["frame"]["raw"]["relative_rms_error"]


def validate(cols: dict, device, imperfections, *, cutoff_hz=CUTOFF_HZ) -> Validation:
    """Eq. (5) from the log's measured states against the log's F/T torque (see the module doc).

    Parameters
    ----------
    cols : dict of str to numpy.ndarray
        The log by column (``igen run``'s names).
    device : igen_cli.device.Device
        The model.
    imperfections : Imperfections
        Of the device file's ``bench:`` keys (built by the caller from ``bench_config``); they
        correct the log: sensing delay plus the DLPF's, IMU alignment, F/T offset and scale,
        friction in the motor rows.
    cutoff_hz : float, optional
        Low-pass cut-off of the compared torques [Hz].

    Returns
    -------
    Validation
        Model and measured torques over the run phase and their relative error.

    Raises
    ------
    igen_cli.errors.IgenValueError
        A log that cannot be validated (see :func:`reconstruct`).
    """
    imp = imperfections
    m = reconstruct(cols, device, cutoff_hz=cutoff_hz, imperfections=imp)
    delay = imp.sensing_delay_s + imp.dlpf_delay_s
    tau_full = model_torque(device.tree, m, delay, imp.R_imu)
    idx = np.flatnonzero(m.run)
    tau = tau_full[idx]
    meas, mod, des = m.tau_ft_f[idx], tau[:, :3], m.tau_des[idx]
    frame = _errors(meas - mod, meas, m.rate_hz)
    motors = None
    tau_mot = drive = None
    if m.tau_drive is not None:
        tau_mot = tau[:, 3:] + m.lowpass(reflected_inertia(device) * m.ddq + imp.friction(m.dq))[idx]
        drive = m.tau_drive[idx]
        e = drive - tau_mot
        motors = {name: {"rms_error_Nm": float(_rms(e[:, k])), "rms_drive_Nm": float(_rms(drive[:, k])),
                         "relative_rms_error": float(_rms(e[:, k]) / max(_rms(drive[:, k]), 1e-15))}
                  for k, name in enumerate(device.tree.motors)}
    nper = int(min(len(idx), 2 ** int(np.log2(max(len(idx) // 2, 16)))))
    f, psd = welch(meas - mod, fs=m.rate_hz, nperseg=nper, axis=0)
    rendering = None
    if np.any(des):
        rendering = _errors(meas - des, des, m.rate_hz)
    summary = {
        "device": {"name": device.name, "path": device.path},
        "samples": int(len(idx)), "rate_hz": m.rate_hz, "t_start_s": float(m.t[idx[0]]),
        "t_end_s": float(m.t[idx[-1]]),
        "reconstruction": {"lowpass": "4th-order Butterworth, zero-phase (sosfiltfilt): states at "
                                      f"{m.state_cutoff_hz:g} Hz, both torques at {cutoff_hz:g} Hz",
                           "cutoff_hz": cutoff_hz, "state_cutoff_hz": m.state_cutoff_hz, "derivatives": f"Savitzky-Golay, cubic, {m.window} samples",
                           "band_hz": list(BAND_HZ), "gyro_bias_rad_s": m.bias.tolist(),
                           "delay_ms": delay * 1e3, "imu_alignment_deg": np.degrees(imp.imu_alignment_rad).tolist(),
                           "ft_offset_Nm": imp.ft_offset_Nm.tolist(), "ft_scale": imp.ft_scale},
        "frame": frame,
        "rms_measured_Nm": _rms(meas, axis=0).tolist(), "rms_model_Nm": _rms(mod, axis=0).tolist(),
        "rms_prescribed_Nm": _rms(des, axis=0).tolist(),
        "rendering": rendering, "motors": motors,
        "error_spectrum": {"frequency_hz": f.tolist(), "psd_Nm2_per_Hz": psd.T.tolist()},
    }
    return Validation(device, m.t[idx], meas, mod, des, drive, tau_mot, f, psd, summary)

