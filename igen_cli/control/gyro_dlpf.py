"""The MPU6050 gyro's digital low-pass filter: its settings, and how much each delays the rate.

The register map (CONFIG 0x1A) gives, for each DLPF_CFG, the gyro's bandwidth and its **delay**:
188 Hz and 1.9 ms for DLPF_CFG 1, the bench's default. The delay is more than a first-order
low-pass at that bandwidth would give (``1 / (2 pi 188 Hz)`` = 0.85 ms), and the delay is what
costs rendering: eq. 8 cancels the wheels' gyroscopic torque against an Omega that is that old
(``control/reference.py``). So the estimate's lag (:func:`igen_cli.control.estimator.estimate_lag_s`),
``igen tune``'s sensing response and the simulated gyro all take the register map's delay,
modelled as a first-order low-pass (time constant ``tau``, the bandwidth's, or the delay where that
is shorter) followed by a pure delay ``delay - tau``.

A requested ``bench.imu.dlpf_hz`` that is not one of the settings gets the nearest (on a log scale):
the setting the serial backend programs (``bench/imu_serial.py``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

DLPF_GYRO_BANDWIDTH_HZ = (256.0, 188.0, 98.0, 42.0, 20.0, 10.0, 5.0)
"""Gyro bandwidth of DLPF_CFG 0..6 (register map, CONFIG 0x1A)."""
DLPF_GYRO_DELAY_S = (0.98e-3, 1.9e-3, 2.8e-3, 4.8e-3, 8.3e-3, 13.4e-3, 18.6e-3)
"""Gyro delay of DLPF_CFG 0..6 (register map, CONFIG 0x1A)."""


class DlpfSetting(NamedTuple):
    """One DLPF_CFG: the register value, its gyro bandwidth [Hz] and delay [s], and the model's
    split of that delay into a first-order low-pass ``tau_s`` and a pure delay ``dead_time_s``."""

    cfg: int
    bandwidth_hz: float
    delay_s: float

    @property
    def tau_s(self) -> float:
        return min(1.0 / (2 * math.pi * self.bandwidth_hz), self.delay_s)

    @property
    def dead_time_s(self) -> float:
        return self.delay_s - self.tau_s


def dlpf_cfg_for(bandwidth_hz: float) -> int:
    """The DLPF_CFG whose gyro bandwidth is nearest to ``bandwidth_hz`` (on a log scale)."""
    return min(range(7), key=lambda i: abs(math.log(DLPF_GYRO_BANDWIDTH_HZ[i] / bandwidth_hz)))


def dlpf_setting(bandwidth_hz: float) -> DlpfSetting:
    """The setting a requested ``bench.imu.dlpf_hz`` gets (see the module docstring)."""
    i = dlpf_cfg_for(bandwidth_hz)
    return DlpfSetting(i, DLPF_GYRO_BANDWIDTH_HZ[i], DLPF_GYRO_DELAY_S[i])
