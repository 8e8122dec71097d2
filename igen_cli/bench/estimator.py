"""Moved: the bench's controller is :mod:`igen_cli.bench.controller`, its pieces in
:mod:`igen_cli.control` (re-exported here for existing imports)."""

from ..control.estimator import RateFilter  # noqa: F401
from ..control.pid import Pid  # noqa: F401
from .controller import BenchController, _tuning_gains  # noqa: F401
