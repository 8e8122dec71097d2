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
* **null-space motion** of a redundant device: not implemented (the only built-in redundant device,
  the prototype, is redundant in its two coaxial flywheel halves, whose null space does not move
  the gimbals away from gimbal lock).

With the robust inverse on, a singular configuration no longer stops a simulation: the law stays
finite and what it costs is judged by the rendering verdict instead.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import IgenError
from ..model.rendering import DEFAULT_SR_DAMPING, DEFAULT_SR_THRESHOLD


@dataclass(frozen=True)
class Steering:
    """The singularity-robust inverse's parameters (see the module docstring)."""

    sr_threshold: float = DEFAULT_SR_THRESHOLD
    sr_damping: float = DEFAULT_SR_DAMPING

    def __post_init__(self):
        if not 0.0 <= self.sr_threshold < 1.0:
            raise IgenError(f"steering: sr_threshold must be in [0, 1), got {self.sr_threshold!r}")
        if not 0.0 <= self.sr_damping <= 10.0:
            raise IgenError(f"steering: sr_damping must be in [0, 10], got {self.sr_damping!r}")

    @property
    def active(self) -> bool:
        return self.sr_threshold > 0 and self.sr_damping > 0

    def renderer_args(self) -> dict:
        """Keywords for :class:`~igen_cli.model.compiled.FastRenderer` (and ``rendering.render``)."""
        return {"sr_threshold": self.sr_threshold, "sr_damping": self.sr_damping}

    def describe(self) -> dict:
        return {"singularity_robust_inverse": {"sr_threshold": self.sr_threshold, "sr_damping": self.sr_damping},
                "null_space": None}

    @classmethod
    def from_device(cls, device):
        """The device's ``tuning.steering`` entry (validated, errors located in the file), or None."""
        from .tuning import validate_tuning
        tuning = validate_tuning(device)
        entry = None if tuning is None else tuning.get("steering")
        return None if entry is None else cls(float(entry["sr_threshold"]), float(entry["sr_damping"]))

    @classmethod
    def from_section(cls, section):
        """From a ``steering:`` mapping ``{sr_threshold, sr_damping}`` (a ``tuning:``/``bench:`` key)."""
        if section is None:
            return None
        if not isinstance(section, dict):
            raise IgenError("steering: expected a mapping with sr_threshold and sr_damping")
        unknown = sorted(set(section) - {"sr_threshold", "sr_damping"})
        if unknown:
            raise IgenError(f"steering: unknown key(s) {unknown}; keys are sr_threshold, sr_damping")
        return cls(float(section.get("sr_threshold", DEFAULT_SR_THRESHOLD)),
                   float(section.get("sr_damping", DEFAULT_SR_DAMPING)))
