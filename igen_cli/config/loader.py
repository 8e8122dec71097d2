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

import numpy as np
import yaml

from ..errors import DeviceFileError
from . import limits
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


def _where(mark):
    return (mark.line + 1, mark.column + 1) if mark is not None else (None, None)


def _flow_too_deep(text, cap):
    """Offset where flow brackets (``[``/``{``) nest deeper than ``cap``, or None. PyYAML's scanner
    looks ahead through every open flow collection before it emits the first event, with quadratic
    cost (1000 ``[`` take half a second), so this runs on the raw text first: a vectorized bracket
    count, then, only if that exceeds ``cap``, a scan that skips quoted strings and comments."""
    raw = np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    step = np.isin(raw, _OPEN).astype(np.int32) - np.isin(raw, _CLOSE).astype(np.int32)
    if not raw.size or np.cumsum(step).max() <= cap:
        return None
    depth, quote, comment, prev = 0, None, False, "\n"
    for k, c in enumerate(text):
        if comment:
            comment = c != "\n"
        elif quote:
            if c == quote:
                quote = None
        elif c in "'\"" and prev in " \t\n[{,:-":
            quote = c
        elif c == "#" and prev in " \t\n":
            comment = True
        elif c in "[{":
            depth += 1
            if depth > cap:
                return k
        elif c in "]}":
            depth = max(depth - 1, 0)
        prev = c
    return None


_OPEN, _CLOSE = np.frombuffer(b"[{", dtype=np.uint8), np.frombuffer(b"]}", dtype=np.uint8)


def _prescan(text, path):
    """Walk the event stream (iterative, cheap) and refuse a document nested deeper than
    ``yaml_depth`` or using more than ``yaml_aliases`` aliases, before PyYAML's recursive composer
    and our :func:`_build` could hit a ``RecursionError`` or expand aliases without end. Returns the
    events, which :func:`_compose` builds the node graph from (the text scanned and parsed once)."""
    max_depth, max_aliases = limits.limit("yaml_depth"), limits.limit("yaml_aliases")
    deep = _flow_too_deep(text, max_depth)
    if deep is not None:
        line, col = text.count("\n", 0, deep) + 1, deep - (text.rfind("\n", 0, deep) + 1) + 1
        raise DeviceFileError(f"nested deeper than {max_depth} levels (limit yaml_depth)", path, line, col)
    depth = aliases = 0
    events = []
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        events.append(event)
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > max_depth:
                raise DeviceFileError(f"nested deeper than {max_depth} levels (limit yaml_depth)", path,
                                      *_where(event.start_mark))
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > max_aliases:
                raise DeviceFileError(f"more than {max_aliases} YAML aliases (limit yaml_aliases)", path,
                                      *_where(event.start_mark))
    return events


class _Replay(yaml.composer.Composer, yaml.resolver.Resolver):
    """PyYAML's composer (and ``SafeLoader``'s resolver) fed the events :func:`_prescan` kept, in
    place of its parser: ``yaml.compose(text, Loader=yaml.SafeLoader)``'s node graph without
    scanning and parsing the text a second time (half of a device file's load)."""

    def __init__(self, events):
        self._events, self._next = events, 0
        yaml.composer.Composer.__init__(self)
        yaml.resolver.Resolver.__init__(self)

    def check_event(self, *choices):
        if self._next < len(self._events):
            return not choices or isinstance(self._events[self._next], choices)
        return False

    def peek_event(self):
        return self._events[self._next] if self._next < len(self._events) else None

    def get_event(self):
        event = self._events[self._next]
        self._next += 1
        return event


def _compose(events):
    """The node graph of the document whose events these are (as ``yaml.compose``)."""
    return _Replay(events).get_single_node()


def _expanded_size(node, path, doc_path, sizes, open_, cap):
    """Values in ``node`` once its aliases are expanded, memoized per shared node (so a "billion
    laughs" file costs its unique nodes, not its expansion); a node met inside itself is a recursive
    alias. Both are refused before :func:`_build` expands anything."""
    key = id(node)
    if key in sizes:
        return sizes[key]
    if key in open_:
        raise DeviceFileError("recursive YAML alias (a value that contains itself)", doc_path,
                              *_where(node.start_mark), format_path(path))
    n = 1
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        open_.add(key)
        items = node.value if isinstance(node, yaml.SequenceNode) else [v for _, v in node.value]
        names = range(len(items)) if isinstance(node, yaml.SequenceNode) else \
            [getattr(k, "value", "?") for k, _ in node.value]
        for name, item in zip(names, items):
            n += 1 + _expanded_size(item, path + (name,), doc_path, sizes, open_, cap)
            if n > cap:
                raise DeviceFileError(f"expands to more than {cap} values once its YAML aliases are expanded "
                                      "(limit yaml_nodes)", doc_path, *_where(node.start_mark), format_path(path))
        open_.discard(key)
    sizes[key] = n
    return n


def _build(node, path, marks, doc_path):
    marks[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        return _build_collection(node, path, marks, doc_path)
    if node.style:  # quoted or block scalar: a string, whatever it looks like
        return node.value
    try:
        value = _SCALAR_LOADER.construct_object(node, deep=True)
    except Exception as exc:  # noqa: BLE001 - PyYAML's constructors raise ValueError, OverflowError, ...
        reason = getattr(exc, "problem", None) or str(exc)     # a MarkedYAMLError's str spans lines
        raise DeviceFileError(f"cannot read the value {node.value[:40]!r}: {' '.join(reason.split())}", doc_path,
                              *_where(node.start_mark), format_path(path)) from None
    if isinstance(value, str) and _FLOAT.match(value):
        return float(value)
    return value


def _build_collection(node, path, marks, doc_path):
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
    return [_build(item, path + (k,), marks, doc_path) for k, item in enumerate(node.value)]


_SCALAR_LOADER = yaml.SafeLoader("")
# Not libyaml's CSafeLoader, though 5x faster (70 ms of a 0.5-s simulate): it accepts tabs as
# separators that PyYAML rejects, so a file would load or not by how PyYAML was built, and its
# messages drop the character at fault ("found character that cannot start any token").


def parse(text: str, path="<string>") -> Document:
    """Parse YAML text into a :class:`Document`; syntax errors become :class:`DeviceFileError`.

    Bounded: a document larger than ``yaml_bytes``, nested deeper than ``yaml_depth``, with more
    than ``yaml_aliases`` aliases or more than ``yaml_nodes`` values once aliases are expanded is
    refused with its location (:mod:`igen_cli.config.limits`)."""
    cap = limits.limit("yaml_bytes")
    if len(text) > cap:
        raise DeviceFileError(f"larger than {cap} characters (limit yaml_bytes)", path)
    try:
        node = _compose(_prescan(text, path))
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        raise DeviceFileError(f"invalid YAML: {exc.problem}", path,
                              mark.line + 1 if mark else None, mark.column + 1 if mark else None) from None
    except yaml.reader.ReaderError as exc:   # a control character, invalid text: locate its position
        pos = exc.position
        line, col = text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1
        char = f" {chr(exc.character)!r}" if isinstance(exc.character, int) else ""
        raise DeviceFileError(f"invalid YAML: {exc.reason}{char}", path, line, col) from None
    except yaml.YAMLError as exc:
        raise DeviceFileError(f"invalid YAML: {' '.join(str(exc).split())}", path) from None
    marks = {}
    if node is not None:
        _expanded_size(node, (), path, {}, set(), limits.limit("yaml_nodes"))
    data = {} if node is None else _build(node, (), marks, path)
    return Document(data, marks, path)


def load(path) -> Document:
    """Read and parse a YAML file."""
    path = Path(path)
    cap = limits.limit("yaml_bytes")
    try:
        with path.open("rb") as fh:
            raw = fh.read(cap + 1)      # never more than the cap: a YAML file named by mistake can be huge
        if len(raw) > cap:
            raise DeviceFileError(f"larger than {cap} bytes (limit yaml_bytes; IGEN_LIMIT_YAML_BYTES raises it)",
                                  path)
        text = raw.decode("utf-8")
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
