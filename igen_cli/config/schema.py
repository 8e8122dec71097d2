"""A small declarative schema for device and scenario files.

Plugins declare their parameters with these fields; validation returns plain Python values in SI
units (a key in another unit says so in its name, e.g. ``speed_rpm``, and its field carries the
``scale`` to SI: a unit name of :data:`igen_cli.config.units.TO_SI`, ``Number(scale="rpm")``,
converted by :func:`igen_cli.config.units.to_si`, the one place for unit conversions) and raises :class:`SchemaError` with the key path, which the loader turns into
``file:line:col: key.path: reason``. No library does "line-numbered errors over YAML with unit
conversion" in a few lines, so this is ours.
"""

from __future__ import annotations

import math
import re

import numpy as np

from ..errors import IgenValueError
from .units import TO_SI, to_si

REQUIRED = object()


class SchemaError(IgenValueError):
    """A value that breaks the schema; ``path`` is the tuple of keys/indices leading to it.

    An :class:`~igen_cli.errors.IgenValueError` (so also a ``ValueError``). The loader
    (:mod:`igen_cli.config.loader`) catches it where it knows the file and turns ``path`` into
    ``file:line:col: key.path: reason`` (:class:`~igen_cli.errors.DeviceFileError`); one that
    escapes unlocated still prints as ``key.path: reason``, never as a traceback."""

    def __init__(self, path, reason):
        self.path, self.reason = tuple(path), reason
        super().__init__(f"{format_path(path)}: {reason}")


def format_path(path) -> str:
    """``params.bodies[2].mass_kg``; a key that is not a plain name (spaces, newlines, brackets, a
    number) is quoted, ``params['a b']``, so a message stays one unambiguous line."""
    out = ""
    for p in path:
        if isinstance(p, int) and not isinstance(p, bool):
            out += f"[{p}]"
        elif isinstance(p, str) and _PLAIN_KEY.match(p):
            out += f".{p}" if out else p
        else:
            out += f"[{p!r}]"
    return out


_PLAIN_KEY = re.compile(r"^[A-Za-z_][\w\-]*$")


def _unit(scale):
    """A field's ``scale``: a known unit name or a positive finite factor (a typo in a schema is a
    programming error, caught when the schema is built, not when a file is read)."""
    if isinstance(scale, str):
        if scale not in TO_SI:
            raise IgenValueError(f"unknown unit {scale!r}; known are {', '.join(TO_SI)}")
    elif not (_is_number(scale) and math.isfinite(scale) and scale > 0):
        raise IgenValueError(f"scale must be a unit name or a positive factor, got {scale!r}")
    return scale


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class Field:
    """Base field: ``default`` (``REQUIRED`` if the key must be given) and a ``doc`` line."""

    kind = "value"

    def __init__(self, default=REQUIRED, doc=""):
        self.default, self.doc = default, doc

    @property
    def required(self):
        return self.default is REQUIRED

    def validate(self, value, path):  # pragma: no cover - interface
        raise NotImplementedError


class Number(Field):
    """A real number; ``scale`` is the file's unit (a name of :data:`~igen_cli.config.units.TO_SI`,
    e.g. ``"deg"``, or a factor); the validated value is SI. Bounds are in the file's unit."""

    kind = "number"

    def __init__(self, default=REQUIRED, doc="", minimum=None, maximum=None, positive=False,
                 scale=1.0, integer=False):
        super().__init__(default, doc)
        self.minimum, self.maximum, self.positive = minimum, maximum, positive
        self.scale, self.integer = _unit(scale), integer

    def validate(self, value, path):
        if not _is_number(value):
            raise SchemaError(path, f"expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise SchemaError(path, f"expected a finite number, got {value!r}")
        if self.integer and value != int(value):
            raise SchemaError(path, f"expected an integer, got {value!r}")
        if self.positive and value <= 0:
            raise SchemaError(path, f"must be positive, got {value!r}")
        if self.minimum is not None and value < self.minimum:
            raise SchemaError(path, f"must be >= {self.minimum}, got {value!r}")
        if self.maximum is not None and value > self.maximum:
            raise SchemaError(path, f"must be <= {self.maximum}, got {value!r}")
        return int(value) if self.integer else float(to_si(float(value), self.scale))


class Anything(Field):
    """Accepted as is: a section that a later stage validates (a device's ``params``)."""

    kind = "mapping"

    def validate(self, value, path):
        return value


class Boolean(Field):
    kind = "boolean"

    def validate(self, value, path):
        if not isinstance(value, bool):
            raise SchemaError(path, f"expected true or false, got {value!r}")
        return value


class String(Field):
    kind = "string"

    def __init__(self, default=REQUIRED, doc="", choices=None):
        super().__init__(default, doc)
        self.choices = choices

    def validate(self, value, path):
        if not isinstance(value, str):
            raise SchemaError(path, f"expected a string, got {type(value).__name__} {value!r}")
        if self.choices is not None and value not in self.choices:
            raise SchemaError(path, f"must be one of {', '.join(self.choices)}; got {value!r}")
        return value


class Vector(Field):
    """A list of numbers; ``unit=True`` requires a non-zero vector and normalizes nothing: a
    non-unit axis is an error (a typo should not silently become another axis)."""

    kind = "vector"

    def __init__(self, default=REQUIRED, doc="", length=3, unit=False, scale=1.0):
        super().__init__(default, doc)
        self.length, self.unit, self.scale = length, unit, _unit(scale)

    def validate(self, value, path):
        if not isinstance(value, (list, tuple)) or len(value) != self.length:
            raise SchemaError(path, f"expected a list of {self.length} numbers, got {value!r}")
        for k, v in enumerate(value):
            if not _is_number(v) or not math.isfinite(v):
                raise SchemaError(tuple(path) + (k,), f"expected a finite number, got {v!r}")
        vec = np.array(value, dtype=float)
        if self.unit:
            norm = float(np.linalg.norm(vec))
            if norm == 0:
                raise SchemaError(path, "axis is zero")
            if abs(norm - 1.0) > 1e-6:
                raise SchemaError(path, f"axis must be a unit vector, its norm is {norm:.6g}")
        return tuple(to_si(vec, self.scale))


class Inertia(Field):
    """An inertia tensor about a centre of mass, kg m^2: three principal values ``[Ixx, Iyy, Izz]``
    or a full 3x3 list. It must be symmetric, positive semi-definite and obey the triangle
    inequality of principal moments (``I1 + I2 >= I3``), which every real body does."""

    kind = "inertia"

    def validate(self, value, path):
        if (isinstance(value, (list, tuple)) and len(value) == 3
                and all(_is_number(v) for v in value)):
            rows = [[value[0], 0, 0], [0, value[1], 0], [0, 0, value[2]]]
        elif (isinstance(value, (list, tuple)) and len(value) == 3
              and all(isinstance(r, (list, tuple)) and len(r) == 3 for r in value)):
            rows = value
        else:
            raise SchemaError(path, "expected [Ixx, Iyy, Izz] or a 3x3 list of numbers")
        for i, row in enumerate(rows):
            for j, v in enumerate(row):
                if not _is_number(v) or not math.isfinite(v):
                    raise SchemaError(path, f"entry ({i}, {j}) is not a finite number: {v!r}")
        I = np.array(rows, dtype=float)
        scale = max(float(np.abs(I).max()), 1e-300)
        if not np.allclose(I, I.T, rtol=0, atol=1e-9 * scale):
            raise SchemaError(path, "not symmetric")
        lam = np.linalg.eigvalsh(I)
        if lam[0] < -1e-9 * scale:
            raise SchemaError(path, f"not positive semi-definite (principal moments {_fmt(lam)})")
        if lam[0] + lam[1] < lam[2] * (1 - 1e-6) - 1e-12 * scale:
            raise SchemaError(path, f"breaks the triangle inequality I1 + I2 >= I3 "
                                    f"(principal moments {_fmt(lam)})")
        return tuple(map(tuple, I))


def _fmt(values):
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


class Mapping(Field):
    """A mapping with known keys; unknown keys are errors (a misspelt key must never be ignored)."""

    kind = "mapping"

    def __init__(self, fields: dict, default=REQUIRED, doc=""):
        super().__init__(default, doc)
        self.fields = fields

    def validate(self, value, path):
        if value is None and not any(f.required for f in self.fields.values()):
            value = {}
        if not isinstance(value, dict):
            raise SchemaError(path, f"expected a mapping, got {type(value).__name__} {value!r}")
        for key in value:
            if key not in self.fields:
                raise SchemaError(tuple(path) + (key,),
                                  f"unknown key; expected one of {', '.join(self.fields)}")
        out = {}
        for key, field in self.fields.items():
            if key in value:
                out[key] = field.validate(value[key], tuple(path) + (key,))
            elif field.required:
                raise SchemaError(path, f"missing required key {key!r}")
            else:
                d = field.default
                out[key] = None if d is None else field.validate(d, tuple(path) + (key,))
        return out


class ListOf(Field):
    """A list of items of one field; ``unique`` names a key whose values must differ."""

    kind = "list"

    def __init__(self, item: Field, default=REQUIRED, doc="", min_length=0, max_length=None, unique=None):
        super().__init__(default, doc)
        self.item, self.min_length, self.max_length, self.unique = item, min_length, max_length, unique

    def validate(self, value, path):
        if not isinstance(value, list):
            raise SchemaError(path, f"expected a list, got {type(value).__name__} {value!r}")
        if len(value) < self.min_length or (self.max_length is not None and len(value) > self.max_length):
            span = f"{self.min_length}..{self.max_length}" if self.max_length is not None else f">= {self.min_length}"
            raise SchemaError(path, f"expected {span} items, got {len(value)}")
        out = [self.item.validate(v, tuple(path) + (k,)) for k, v in enumerate(value)]
        if self.unique:
            seen = {}
            for k, item in enumerate(out):
                name = item.get(self.unique) if isinstance(item, dict) else None
                if name in seen:
                    raise SchemaError(tuple(path) + (k, self.unique),
                                      f"duplicate name {name!r} (also item {seen[name]})")
                seen[name] = k
        return out


def describe(field: Field, indent: str = "") -> list[str]:
    """Reference lines for a schema (``igen plugins --schema`` and the README)."""
    lines = []
    if isinstance(field, Mapping):
        for key, f in field.fields.items():
            req = "required" if f.required else f"default {f.default!r}" if not isinstance(f, Mapping) else "optional"
            lines.append(f"{indent}{key} ({f.kind}, {req}){': ' + f.doc if f.doc else ''}")
            if isinstance(f, Mapping):
                lines += describe(f, indent + "  ")
            elif isinstance(f, ListOf) and isinstance(f.item, Mapping):
                lines += describe(f.item, indent + "  - ")
    return lines
