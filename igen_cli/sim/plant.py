"""Moved to :mod:`igen_cli.control.plant` (re-exported here for existing imports)."""

from ..control.plant import DRIVES, MotorPlant, plants, reachable_configurations  # noqa: F401
