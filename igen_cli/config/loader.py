"""Read YAML safely, keeping where every key and value sits in the file.

``yaml.safe_load`` forgets positions and silently keeps the last of two duplicate keys. We compose
the node graph with PyYAML's safe loader (so a file never runs code), build plain Python values
ourselves, and record ``path -> (line, column)`` for every mapping key and value, so that a schema
error can say ``devices/dgg.yaml:14:5: params.flywheel.inertia_kg_m2: not positive definite``.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import yaml

from ..errors import DeviceFileError
from .schema import SchemaError, format_path

# YAML 1.1 (PyYAML) reads "1e-3" as a string; people write it, so accept it as the number it means.
_FLOAT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


class Document:
    """Plain data of a YAML file plus the position of every node, for error messages."""

    def __init__(self, data, marks, path):
        self.data, self.marks, self.path = data, marks, str(path)

    def error(self, key_path, reason) -> DeviceFileError:
        """A :class:`DeviceFileError` located at the deepest known prefix of ``key_path``."""
        key_path = tuple(key_path)
        for k in range(len(key_path), -1, -1):
            if key_path[:k] in self.marks:
                line, col = self.marks[key_path[:k]]
                return DeviceFileError(reason, self.path, line, col, format_path(key_path))
        return DeviceFileError(reason, self.path, None, None, format_path(key_path))

    def validate(self, field, data=None, prefix=()):
        """Validate ``data`` (default: the whole document) with a schema field; errors get located."""
        try:
            return field.validate(self.data if data is None else data, tuple(prefix))
        except SchemaError as exc:
            raise self.error(exc.path, exc.reason) from None


def _build(node, path, marks, doc_path):
    marks[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        out = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise DeviceFileError("mapping keys must be plain names", doc_path,
                                      key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            key = key_node.value
            if key == "<<":
                raise DeviceFileError("YAML merge keys are not supported", doc_path,
                                      key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            if key in out:
                raise DeviceFileError(f"duplicate key (first at line {marks[path + (key,)][0]})", doc_path,
                                      key_node.start_mark.line + 1, key_node.start_mark.column + 1,
                                      format_path(path + (key,)))
            out[key] = _build(value_node, path + (key,), marks, doc_path)
            marks[path + (key,)] = (key_node.start_mark.line + 1, key_node.start_mark.column + 1)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_build(item, path + (k,), marks, doc_path) for k, item in enumerate(node.value)]
    if node.style:  # quoted or block scalar: a string, whatever it looks like
        return node.value
    value = _SCALAR_LOADER.construct_object(node, deep=True)
    if isinstance(value, str) and _FLOAT.match(value):
        return float(value)
    return value


_SCALAR_LOADER = yaml.SafeLoader("")


def parse(text: str, path="<string>") -> Document:
    """Parse YAML text into a :class:`Document`; syntax errors become :class:`DeviceFileError`."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        raise DeviceFileError(f"invalid YAML: {exc.problem}", path,
                              mark.line + 1 if mark else None, mark.column + 1 if mark else None) from None
    except yaml.YAMLError as exc:
        raise DeviceFileError(f"invalid YAML: {exc}", path) from None
    marks = {}
    data = {} if node is None else _build(node, (), marks, path)
    return Document(data, marks, path)


def load(path) -> Document:
    """Read and parse a YAML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DeviceFileError(f"cannot read: {exc.strerror or exc}", path) from None
    except UnicodeDecodeError:
        raise DeviceFileError("not a UTF-8 text file", path) from None
    return parse(text, path)


def builtin_files(package: str) -> dict:
    """The YAML files shipped in a data package (``igen_devices``, ``igen_scenarios``): name -> path."""
    root = resources.files(package)
    return {Path(p.name).stem: Path(str(p)) for p in sorted(root.iterdir(), key=lambda p: p.name)
            if p.name.endswith(".yaml")}
