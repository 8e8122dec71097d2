"""Synthetic hand motions for the motion-log tests and benchmarks (never a constant tuned to a file)."""

import numpy as np


def vigorous_hand(duration_s=60.0, rate_hz=200.0, seed=0, rms_rad_s=1.5, noise_rad_s=0.003, bias_rad_s=0.01):
    """``(t, omega)``: a vigorous hand-held motion as a MEMS gyro logs it.

    A sum of 40 random sines per axis, 0.2-6 Hz with a 1/f amplitude roll-off, plus a quick flick
    (a 40-80 ms Gaussian pulse of 2.5-4 rad/s about a random axis) every 1-3 s, scaled to
    ``rms_rad_s`` per axis (peaks come out at 5-7 rad/s), plus white noise (a MEMS gyro's
    ~0.01 deg/s/sqrt(Hz) density over a 100 Hz band is ~0.002 rad/s rms), a constant bias and the
    16-bit quantization of a +-2000 deg/s sensor."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    omega = np.zeros((t.size, 3))
    for k in range(3):
        f = rng.uniform(0.2, 6.0, 40)
        a = 1.0 / f * rng.uniform(0.5, 1.5, 40)
        phase = rng.uniform(0, 2 * np.pi, 40)
        x = (a[:, None] * np.sin(2 * np.pi * f[:, None] * t + phase[:, None])).sum(0)
        omega[:, k] = x / np.sqrt(np.mean(x * x))
    t_flick = np.cumsum(rng.uniform(1.0, 3.0, int(duration_s) + 1))
    for tc in t_flick[t_flick < duration_s - 0.5]:
        axis = rng.normal(size=3)
        pulse = rng.uniform(2.5, 4.0) * np.exp(-0.5 * ((t - tc) / rng.uniform(0.04, 0.08)) ** 2)
        omega += pulse[:, None] * axis / np.linalg.norm(axis)
    omega *= rms_rad_s / np.sqrt(np.mean(omega * omega, axis=0))
    omega += rng.normal(scale=noise_rad_s, size=omega.shape) + bias_rad_s
    lsb = np.radians(4000.0) / 65536
    return t, np.round(omega / lsb) * lsb


def write_igen_csv(path, t, omega):
    np.savetxt(path, np.column_stack([t, omega]), delimiter=",", header="t,wx,wy,wz", comments="", fmt="%.17g")
    return path


def hand_with_turns(duration_s=240.0, rate_hz=100.0, seed=123, rms_rad_s=0.9, turn_every_s=20.0):
    """``(t, omega)``: another generator than :func:`vigorous_hand` (so a design is tried on motions
    of another shape): 0.3-4 Hz band-limited noise scaled to ``rms_rad_s`` per axis, plus a 90 deg
    turn about a random axis (a raised-cosine rate pulse over 0.8-1.4 s) every ``turn_every_s``
    (net rotations the washout must bring the gimbals back from), white noise and a constant bias."""
    from scipy.signal import butter, sosfiltfilt
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    sos = butter(4, [0.3, 4.0], btype="band", fs=rate_hz, output="sos")
    omega = sosfiltfilt(sos, rng.normal(size=(t.size, 3)), axis=0)
    omega *= rms_rad_s / omega.std(axis=0)
    for tc in np.arange(turn_every_s / 2, duration_s - turn_every_s / 2, turn_every_s):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        span = rng.uniform(0.8, 1.4)
        pulse = (np.pi / 2) / span * np.where(np.abs(t - tc) < span / 2, 1 + np.cos(2 * np.pi * (t - tc) / span), 0.0)
        omega += pulse[:, None] * axis * rng.choice([-1, 1])
    return t, omega + rng.normal(scale=0.003, size=omega.shape) + 0.005
