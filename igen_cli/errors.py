"""Exceptions of igen. Library code raises these; only the CLI edge turns them into messages.

They subclass builtins (as python-control does, ``ControlArgument(TypeError)``) so callers can
catch either: a bad value is an :class:`IgenValueError`, i.e. both an :class:`IgenError` (the CLI
prints it without a traceback) and a :class:`ValueError` (what a library caller expects).

The tree (what each one says):

* :class:`IgenError`: anything igen reports to a user without a traceback.

  * :class:`IgenValueError` (``ValueError``): a value that is not acceptable (an option, a
    parameter, a number in a file). :class:`~igen_cli.config.schema.SchemaError` (a value that
    breaks a schema, with its key path), :class:`DeviceFileError` (the same, located as
    ``file:line:col: key.path: reason``) and :class:`ModelError` (a tree that is not physical)
    are value errors.
  * :class:`SingularityError` (``ArithmeticError``): eq. (8) has no solution there.
  * :class:`DesignNotMetError` (``RuntimeError``): no design of the searched family meets its targets.
  * :class:`PluginError` (``RuntimeError``): a plugin that cannot be found or loaded.
  * :class:`MissingTuningError` (``LookupError``): a device without its ``tuning:`` section.
"""


class IgenError(Exception):
    """Base of every error igen reports to a user without a traceback."""


class IgenValueError(IgenError, ValueError):
    """A value igen cannot accept: the cause is the value, not the machine (an option, a key in a
    file, a protocol parameter). Catchable as ``ValueError`` by library callers."""


class ModelError(IgenValueError):
    """A rigid-body tree that is not physically meaningful."""


class DeviceFileError(IgenValueError):
    """A device or scenario file that fails validation: ``file:line:col: key.path: reason``."""

    def __init__(self, reason, path="<string>", line=None, column=None, key=""):
        self.reason, self.path, self.line, self.column, self.key = reason, path, line, column, key
        where = str(path)
        if line is not None:
            where += f":{line}"
            if column is not None:
                where += f":{column}"
        super().__init__(f"{where}: {key + ': ' if key else ''}{reason}")


class SingularityError(IgenError, ArithmeticError):
    """The rendering law's M12 has lost rank: the requested torque cannot be produced (eq. 8)."""

    def __init__(self, message, measure=None, index=None):
        self.measure, self.index = measure, index
        super().__init__(message)


class DesignNotMetError(IgenError, RuntimeError):
    """A design (``igen tune``) that cannot meet its targets: no candidate of the searched family
    does. The CLI edge reports it with the 'target missed' exit code (4), not as bad input."""


class PluginError(IgenError, RuntimeError):
    """A concept plugin that cannot be found or loaded."""


class MissingTuningError(IgenError, LookupError):
    """A device asked for its ``tuning:`` section (the washout, the gains) has none. ``device`` is
    the device; the CLI edge adds how to get one (``igen tune``)."""

    def __init__(self, device):
        self.device = device
        super().__init__(f"device {device.name} ({device.path}) has no tuning: section")


def format_below(value: float, bound: float, digits: int = 4) -> str:
    """``"value < bound"`` with as many significant digits as it takes for the printed numbers to
    show the comparison (a stop located at a threshold crossing read "0.01 < 0.01" at 4 digits)."""
    for d in range(digits, 18):
        a, b = f"{value:.{d}g}", f"{bound:.{d}g}"
        if a != b and float(a) < float(b):
            return f"{a} < {b}"
    return f"{value!r} < {bound!r}"
