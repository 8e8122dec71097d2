"""The bench's sensors as data: the datasheet figures the simulated bench simulates them with, and the
noise each adds to a measurement of the loop (issue 9: the estimator's design predicts what the
noise costs the rendering, :func:`igen_cli.control.rate_loop.noise_rms`).

One copy: :mod:`igen_cli.bench.simbench` draws its noise from these figures, the linearised loop
(:mod:`igen_cli.control.rate_loop`) propagates the same figures to the hand's torque.
"""

from __future__ import annotations

import math

import numpy as np

GYRO_NOISE_DENSITY = 0.005
"""MPU6050 gyro rate noise density, deg/s/sqrt(Hz) (datasheet)."""
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)
"""MPU6050 gyro sensitivity for FS_SEL 0..3 (+-250, 500, 1000, 2000 deg/s), datasheet table 6.1."""
GYRO_RANGES_DPS = (250, 500, 1000, 2000)
GYRO_BIAS_SIGMA_DEG_S = 1.0
"""The simulated gyro's zero-rate offset, sigma per axis (deg/s; the datasheet allows +-20; the
bench calibrates it out of Omega at rest, but the counts carry it, so it eats into the full scale)."""
MINI40_TORQUE_COUNT = 1.0 / 4000
"""ATI Mini40 SI-40-2 torque resolution, N m a count (the simulated pair: one count of noise)."""
MINI40_FORCE_COUNT = 1.0 / 100
"""Its force resolution, N a count."""
FT_TORQUE_SIGMA_NM = MINI40_TORQUE_COUNT * math.sqrt(1 + 1 / 12)
"""The F/T torque reading's noise a sample (N m, each axis): one count of noise and its quantization."""
VELOCITY_OBSERVER_HZ = 200.0
"""The drives' velocity observer: the difference of quantized positions over the period, low-passed."""


def gyro_lsb(range_deg_s) -> float:
    """The MPU6050's counts per deg/s at the full scale ``range_deg_s`` (250, 500, 1000, 2000)."""
    return GYRO_LSB_PER_DPS[GYRO_RANGES_DPS.index(int(range_deg_s))]


def gyro_sigma_deg_s(sample_rate_hz) -> float:
    """The gyro's white noise a sample (deg/s): the density over the sample rate's Nyquist band."""
    return GYRO_NOISE_DENSITY * math.sqrt(float(sample_rate_hz) / 2)


def encoder_resolution_rad(device, config) -> np.ndarray:
    """A count of each motor's encoder at the joint, ``2 pi / (cpr ratio)`` rad
    (``bench.motors.encoder_counts_per_rev`` on the motor side; ratio 1 without a ``motors:`` entry)."""
    cpr = float(config["motors"]["encoder_counts_per_rev"])
    acts = [device.actuators.get(m) for m in device.tree.motors]
    return np.array([2 * math.pi / (cpr * (a.ratio if a else 1.0)) for a in acts])


def measurement_noise(device, config, with_ft) -> np.ndarray:
    """Standard deviations of the noise on one tick's measurements, in the linearised loop's order
    (:func:`igen_cli.control.rate_loop.closed_loop`): the gyro (3, rad/s: white noise and the int16
    count's quantization), the encoders (n, rad: a count's quantization, ``2 pi / (cpr ratio)`` /
    sqrt(12)), the drives' speeds (n, rad/s: the velocity observer's ``a / dt`` times the
    difference of two quantized positions, taken white) and, ``with_ft``, the F/T torque (3, N m: one
    count of noise and its quantization). Quantization as white noise of a count / sqrt(12): the
    samples move by many counts a tick while the device moves."""
    imu = config["imu"]
    lsb = gyro_lsb(imu["gyro_range_deg_s"])
    gyro = math.radians(math.hypot(gyro_sigma_deg_s(imu["sample_rate_hz"]), 1.0 / lsb / math.sqrt(12)))
    enc = encoder_resolution_rad(device, config) / math.sqrt(12)
    dt = 1.0 / float(config["loop_rate_hz"])
    a_v = 1.0 - math.exp(-2 * math.pi * VELOCITY_OBSERVER_HZ * dt)
    parts = [np.full(3, gyro), enc, a_v / dt * math.sqrt(2) * enc]
    if with_ft:
        parts.append(np.full(3, FT_TORQUE_SIGMA_NM))
    return np.concatenate(parts)
