"""Steering (issue 10): keep a device away from its singular configurations while it renders.

Three parts, each where it belongs:

* **singularity-robust inverse** near a singular ``M12`` (damped least squares, the damping rising as
  ``sigma_min/sigma_max`` falls below ``sr_threshold``): the law itself, in
  :mod:`igen_cli.model.rendering` (numpy reference) and ``model/compiled/kernels.py::_law``
  (compiled), switched on by packing ``(sr_threshold, sr_damping)`` into the renderer
  (:meth:`Steering.renderer_args`). Exactly eq. (8) wherever the measure is above the threshold;
  bounded at the singularity; the torque it does not render is reported against eq. (7).
* **re-homing at low frequency**: the washout (:mod:`igen_cli.control.washout`), designed for the
  motion by :func:`igen_cli.control.washout_design.design_for_motion` (``--washout auto``).
* **null-space motion** of a redundant device (``n > 3`` motors): ``q_ddot += (I - M12^+ M12) z``,
  ``z = ns_gain grad(sigma_min/sigma_max) - ns_damping q_dot``, in the same two copies of the law
  (packed after the robust inverse's parameters). It leaves eq. (5)'s torque unchanged (``M12`` times
  the projector is zero). Its gains are designed (:func:`design_null_space`), not tuned: the free
  motion is a second-order system in the null-space coordinate ``s``, ``s_ddot = ns_gain dmu/ds -
  ns_damping s_dot``; about a configuration where the measure ``mu`` has curvature ``c`` along the
  null space, ``ns_gain = w^2 / c`` and ``ns_damping = 2 zeta w`` give a natural frequency ``w``
  (default 0.5 Hz: the lower edge of the band the hand feels, where the washout acts too) and
  damping ``zeta = 1``. For the prototype the null space is the two coaxial flywheel halves'
  counter-rotation (``I - M12^+ M12`` has zero gimbal rows, measured to rounding), along which the
  measure does not change (``c = 0``): the gradient gain is then 0, and only the damping acts (it
  equalizes the halves' speeds); the null space cannot move its gimbals away from gimbal lock.

With the robust inverse on, a singular configuration no longer stops a simulation: the law stays
finite and what it costs is judged by the rendering verdict instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import IgenError
from ..model.rendering import DEFAULT_SR_DAMPING, DEFAULT_SR_THRESHOLD


NULL_SPACE_HZ = 0.5
"""Natural frequency of the designed null-space motion (:func:`design_null_space`)."""
NULL_SPACE_ZETA = 1.0
"""Its damping ratio (critically damped: the free motion settles without overshoot)."""
KEYS = ("sr_threshold", "sr_damping", "ns_gain_rad2_per_s2", "ns_damping_per_s")
"""The ``tuning.steering`` keys, in the order of :class:`Steering`'s fields."""


def design_null_space(tree, f_hz=NULL_SPACE_HZ, zeta=NULL_SPACE_ZETA, q=None, step=1e-3):
    """``(ns_gain, ns_damping, curvature)`` for a natural frequency ``f_hz`` and damping ``zeta`` of
    the null-space motion about ``q`` (home by default; module docstring). The curvature ``c`` is
    the largest ``|d^2 mu / ds^2|`` along an orthonormal basis of the null space of ``M12`` (central
    differences of step ``step`` rad); where it is negligible (the measure does not change along the
    null space, the prototype) the gradient gain is 0. A device without redundancy gets ``(0, 0, 0)``."""
    import numpy as np

    from ..model import dynamics
    from ..model.rendering import singularity_measure
    n = tree.n_motors
    if n <= 3:
        return 0.0, 0.0, 0.0
    q = np.zeros(n) if q is None else np.asarray(q, float)
    M12 = dynamics.mass_matrix(tree, q)[:3, 3:]
    _, sv, vt = np.linalg.svd(M12)
    basis = vt[int(np.sum(sv > sv[0] * 1e-12)):]              # rows spanning the null space
    m0 = float(singularity_measure(tree, q))
    c = 0.0
    for v in basis:
        mp, mm = (float(singularity_measure(tree, q + sgn * step * v)) for sgn in (1.0, -1.0))
        c = max(c, abs(mp - 2 * m0 + mm) / step ** 2)
    w = 2 * math.pi * f_hz
    gain = w * w / c if c > 1e-6 * max(m0, 1e-12) else 0.0
    return float(gain), float(2 * zeta * w), float(c)


@dataclass(frozen=True)
class Steering:
    """The steering's parameters (see the module docstring): the singularity-robust inverse
    (``sr_threshold``, ``sr_damping``) and the null-space motion (``ns_gain`` in rad^2/s^2 per unit
    gradient of the measure, ``ns_damping`` in 1/s; zero: off)."""

    sr_threshold: float = DEFAULT_SR_THRESHOLD
    sr_damping: float = DEFAULT_SR_DAMPING
    ns_gain: float = 0.0
    ns_damping: float = 0.0

    def __post_init__(self):
        if not 0.0 <= self.sr_threshold < 1.0:
            raise IgenError(f"steering: sr_threshold must be in [0, 1), got {self.sr_threshold!r}")
        if not 0.0 <= self.sr_damping <= 10.0:
            raise IgenError(f"steering: sr_damping must be in [0, 10], got {self.sr_damping!r}")
        if not (0.0 <= self.ns_gain < math.inf):
            raise IgenError(f"steering: ns_gain must be >= 0 and finite, got {self.ns_gain!r}")
        if not (0.0 <= self.ns_damping < math.inf):
            raise IgenError(f"steering: ns_damping must be >= 0 and finite, got {self.ns_damping!r}")

    @classmethod
    def designed(cls, device, f_hz=NULL_SPACE_HZ, zeta=NULL_SPACE_ZETA):
        """The default robust inverse with the null-space gains designed for ``device``
        (:func:`design_null_space`): what ``igen simulate --washout auto`` uses."""
        gain, damping, _ = design_null_space(device.tree, f_hz, zeta)
        return cls(DEFAULT_SR_THRESHOLD, DEFAULT_SR_DAMPING, gain, damping)

    @property
    def null_space(self) -> bool:
        return self.ns_gain > 0 or self.ns_damping > 0

    @property
    def active(self) -> bool:
        return (self.sr_threshold > 0 and self.sr_damping > 0) or self.null_space

    def renderer_args(self) -> dict:
        """Keywords for :class:`~igen_cli.model.compiled.FastRenderer` (and ``rendering.render``)."""
        return {"sr_threshold": self.sr_threshold, "sr_damping": self.sr_damping,
                "ns_gain": self.ns_gain, "ns_damping": self.ns_damping}

    def describe(self) -> dict:
        return {"singularity_robust_inverse": {"sr_threshold": self.sr_threshold, "sr_damping": self.sr_damping},
                "null_space": {"ns_gain_rad2_per_s2": self.ns_gain, "ns_damping_per_s": self.ns_damping}
                if self.null_space else None}

    @classmethod
    def from_device(cls, device):
        """The device's ``tuning.steering`` entry (validated, errors located in the file), or None."""
        from ..config.tuning import validate_tuning
        tuning = validate_tuning(device)
        entry = None if tuning is None else tuning.get("steering")
        return None if entry is None else cls(*(float(entry.get(k) or 0.0) for k in KEYS))

    def section(self) -> dict:
        """The ``steering:`` mapping of a ``tuning:``/``bench:`` section (:meth:`from_section`'s inverse)."""
        return dict(zip(KEYS, (self.sr_threshold, self.sr_damping, self.ns_gain, self.ns_damping)))

    @classmethod
    def from_section(cls, section):
        """From a ``steering:`` mapping ``{sr_threshold, sr_damping, ns_gain_rad2_per_s2,
        ns_damping_per_s}`` (a ``tuning:``/``bench:`` key)."""
        if section is None:
            return None
        if not isinstance(section, dict):
            raise IgenError("steering: expected a mapping with sr_threshold and sr_damping")
        unknown = sorted(set(section) - set(KEYS))
        if unknown:
            raise IgenError(f"steering: unknown key(s) {unknown}; keys are {', '.join(KEYS)}")
        return cls(float(section.get("sr_threshold", DEFAULT_SR_THRESHOLD)),
                   float(section.get("sr_damping", DEFAULT_SR_DAMPING)),
                   float(section.get("ns_gain_rad2_per_s2", 0.0)), float(section.get("ns_damping_per_s", 0.0)))
