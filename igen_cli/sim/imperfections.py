"""What a real bench gets wrong that the model does not have: joint friction, IMU misalignment,
F/T offset and scale, sensing delay (issue 13).

One copy of each small law, shared by the simulated bench's plant (``igen run --plant``, where a
device file's ``bench:`` keys are the truth) and by ``igen validate`` / ``--identify`` (where they
are the calibration applied to a log, or the quantities estimated from it):

* friction at a joint: ``tau_f = coulomb tanh(q_dot / v0) + viscous q_dot`` (``v0`` =
  :data:`FRICTION_VELOCITY_RAD_S`), opposing the motor torque: the
  dynamics see ``tau_m - tau_f`` (the friction ``Phi`` eq. 6 neglects);
* the gyro measures ``gyro = R_imu Omega_B`` with ``R_imu = Exp(alignment)`` (rotation vector);
* the F/T reads ``scale * tau_a + offset`` (eq. 5's ``tau_a``);
* the IMU's samples reach the loop ``sensing_delay_ms`` late (plus the DLPF's group delay).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.gyro_dlpf import dlpf_setting

FRICTION_VELOCITY_RAD_S = 0.05
"""Coulomb friction is ``coulomb tanh(q_dot / FRICTION_VELOCITY_RAD_S)``: smooth through zero speed
(a sign function would chatter in a fixed-step plant and has no derivative for the identification)."""


def rotation(rotvec):
    """``Exp(hat(rotvec))`` by Rodrigues' formula.

    Parameters
    ----------
    rotvec : array_like, shape (3,)
        Rotation vector [rad] (axis times angle).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        The rotation matrix.
    """
    v = np.asarray(rotvec, float)
    th = float(np.linalg.norm(v))
    if th < 1e-15:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def friction_basis(q_dot):
    """The two friction regressors per motor (linear in the Coulomb and viscous coefficients, which
    is what identification fits).

    Parameters
    ----------
    q_dot : array_like, shape (..., n)
        Joint speeds [rad/s].

    Returns
    -------
    coulomb, viscous : numpy.ndarray, shape (..., n)
        ``tanh(q_dot / v0)`` (a smooth sign, ``v0 = FRICTION_VELOCITY_RAD_S``) and ``q_dot``.
    """
    q_dot = np.asarray(q_dot, float)
    return np.tanh(q_dot / FRICTION_VELOCITY_RAD_S), q_dot


def friction_torque(q_dot, coulomb, viscous):
    """Friction torque at the joints, opposing the motion (subtracted from eq. 6's motor torque
    by the plant).

    Parameters
    ----------
    q_dot : array_like, shape (..., n)
        Joint speeds [rad/s].
    coulomb : array_like, shape (n,)
        Coulomb friction [N m].
    viscous : array_like, shape (n,)
        Viscous friction [N m s/rad].

    Returns
    -------
    numpy.ndarray, shape (..., n)
        ``coulomb tanh(q_dot / v0) + viscous q_dot`` [N m].
    """
    c, v = friction_basis(q_dot)
    return coulomb * c + viscous * v


def dlpf_delay_s(dlpf_hz):
    """The MPU6050 DLPF's delay for the setting nearest ``dlpf_hz`` (register map: 1.9 ms at 188 Hz;
    :mod:`igen_cli.control.gyro_dlpf`).

    Parameters
    ----------
    dlpf_hz : float
        The DLPF bandwidth [Hz].

    Returns
    -------
    float
        The delay [s].
    """
    return dlpf_setting(float(dlpf_hz)).delay_s


@dataclass(frozen=True)
class Imperfections:
    """The ``bench:`` keys of one device file, SI units, motor order of its tree.

    Attributes
    ----------
    coulomb_Nm, viscous_Nm_s_per_rad : numpy.ndarray, shape (n,)
        Joint friction (see :func:`friction_torque`).
    imu_alignment_rad : numpy.ndarray, shape (3,)
        The IMU's misalignment as a rotation vector [rad] (:attr:`R_imu`).
    ft_offset_Nm : numpy.ndarray, shape (3,)
        The F/T sensor's torque offset [N m].
    ft_scale : float
        Its scale factor.
    sensing_delay_s, dlpf_delay_s : float
        The bench's sensing delay and the IMU filter's delay [s].
    """

    coulomb_Nm: np.ndarray
    viscous_Nm_s_per_rad: np.ndarray
    imu_alignment_rad: np.ndarray
    ft_offset_Nm: np.ndarray
    ft_scale: float
    sensing_delay_s: float
    dlpf_delay_s: float

    @classmethod
    def from_config(cls, cfg, motors):
        """From :func:`~igen_cli.bench.backends.bench_config`'s result."""
        fr = cfg["motors"]["friction"]
        zero = {"coulomb_Nm": 0.0, "viscous_Nm_s_per_rad": 0.0}
        return cls(coulomb_Nm=np.array([fr.get(m, zero)["coulomb_Nm"] for m in motors]),
                   viscous_Nm_s_per_rad=np.array([fr.get(m, zero)["viscous_Nm_s_per_rad"] for m in motors]),
                   imu_alignment_rad=np.radians(np.asarray(cfg["imu"]["alignment_deg"], float)),
                   ft_offset_Nm=np.asarray(cfg["ft"]["offset_Nm"], float), ft_scale=float(cfg["ft"]["scale"]),
                   sensing_delay_s=float(cfg["sensing_delay_ms"]) * 1e-3,
                   dlpf_delay_s=dlpf_delay_s(cfg["imu"]["dlpf_hz"]))

    @property
    def has_friction(self):
        return bool(np.any(self.coulomb_Nm) or np.any(self.viscous_Nm_s_per_rad))

    @property
    def R_imu(self):
        return rotation(self.imu_alignment_rad)

    def friction(self, q_dot):
        return friction_torque(q_dot, self.coulomb_Nm, self.viscous_Nm_s_per_rad)
