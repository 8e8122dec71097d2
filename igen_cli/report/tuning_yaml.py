"""Writing the ``tuning:`` section into a user's device file (``igen tune --write`` / ``--out``).

ruamel.yaml's round trip keeps the rest of the file as the user wrote it: key order, comments,
quoting, the indentation it guesses from the file. Only the ``tuning:`` value is replaced (or
appended at the end). Values are written so that igen's own loader (YAML 1.1) reads back exactly
what was meant: floats to 10 significant digits with a dot or an exponent (``1.0e-05``), ``.inf``,
``null``, strings double-quoted (a bare ``2024``, ``yes``, ``1e3`` or ``null`` would read back as a
number, a bool or None), mappings in block style, lists in flow style.

Read back by :func:`igen_cli.config.tuning.tuning_entries` (the caller validates the written file).
"""

from __future__ import annotations

import io
import math
import re

import numpy as np
from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.scalarstring import DoubleQuotedScalarString
from ruamel.yaml.util import load_yaml_guess_indent


def _float_text(v: float) -> str:
    if not math.isfinite(v):
        return ".inf" if v > 0 else "-.inf" if v < 0 else ".nan"
    text = repr(float(f"{v:.10g}"))
    if "e" in text and "." not in text.split("e")[0]:       # YAML 1.1 needs the dot: 1e-05 -> 1.0e-05
        mantissa, exp = text.split("e")
        text = f"{mantissa}.0e{exp}"
    return text


class _Float(float):
    """A float written as :func:`_float_text` says."""


def _node(v):
    """``v`` as a ruamel node of the style this module writes (see the module docstring)."""
    if isinstance(v, dict):
        m = CommentedMap()
        for k, x in v.items():
            m[k] = _node(x)
        return m
    if isinstance(v, (list, tuple)):
        s = CommentedSeq(_node(x) for x in v)
        s.fa.set_flow_style()
        return s
    if v is None or isinstance(v, (bool, np.bool_)):
        return None if v is None else bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return _Float(v)
    return DoubleQuotedScalarString(str(v))


def _yaml(indent=2, sequence=4, offset=2) -> YAML:
    y = YAML()                                  # round trip
    y.preserve_quotes = True
    y.width = 4096                              # never fold a user's long line
    y.indent(mapping=indent, sequence=sequence, offset=offset)
    rep = y.representer
    rep.add_representer(_Float, lambda r, d: r.represent_scalar("tag:yaml.org,2002:float", _float_text(d)))
    rep.add_representer(type(None), lambda r, d: r.represent_scalar("tag:yaml.org,2002:null", "null"))
    return y


def _last_post_comment(node, pop=False):
    """The comment tokens ruamel attaches after the deepest last entry of ``node`` (the blank lines
    and comments that, in the file, come before the NEXT top-level key), removed with ``pop``."""
    while isinstance(node, CommentedMap) and node:
        key = list(node)[-1]
        if isinstance(node[key], CommentedMap) and node[key]:
            node = node[key]
            continue
        item = node.ca.items.get(key)
        if item is None or len(item) < 3 or item[2] is None:
            return None
        tok = item[2]
        if pop:
            item[2] = None
        return tok
    return None


def _set_last_post_comment(node, tok):
    while isinstance(node[list(node)[-1]], CommentedMap) and node[list(node)[-1]]:
        node = node[list(node)[-1]]
    node.ca.items.setdefault(list(node)[-1], [None, None, None, None])[2] = tok


def _mapping_indent(text: str) -> int:
    """The file's mapping indentation: the smallest indent of a nested ``key:`` line (2 if none)."""
    widths = [len(m.group(1)) for m in re.finditer(r"^( +)[^\s#\-][^#\n]*?:(\s|$)", text, re.M)]
    return min(widths, default=2)


def write_section(text: str, key: str, section: dict, header=()) -> str:
    """``text`` (a device file) with its top-level ``key:`` value replaced by ``section`` (appended
    at the end if absent), ``header`` lines as comments at the top of the section. Everything else
    in the file is kept as written."""
    ind = _mapping_indent(text)
    seq, bsi = (load_yaml_guess_indent(text)[1:] if text.strip() else (None, None))
    y = _yaml(ind, seq if bsi is not None else ind + 2, bsi if bsi is not None else 2)
    new = _node(section)
    if header and len(new):
        new.yaml_set_start_comment("\n".join(header), indent=ind)
    data = y.load(text) if text.strip() else None
    out = io.StringIO()
    if not isinstance(data, CommentedMap) or key not in data:
        # appended: the file's own text stays byte for byte, a blank line, then the section
        y.dump(CommentedMap([(key, new)]), out)
        sep = "" if not text or text.endswith("\n") else "\n"
        return text + sep + ("\n" if text.strip() else "") + out.getvalue()
    old = data[key]
    tok = _last_post_comment(old, pop=True) if isinstance(old, CommentedMap) else None
    data[key] = new
    data.ca.items.pop(key, None)               # the old section's own header comment goes with it
    if tok is not None and len(new):
        _set_last_post_comment(new, tok)       # the comments before the next key stay before it
    y.dump(data, out)
    return _keep_blank_line_before(text, out.getvalue(), key)


def _keep_blank_line_before(before: str, after: str, key: str) -> str:
    """ruamel.yaml drops the blank line that follows a flow-style mapping (``{...}``) when it is the
    last value before ``key:``; put it back where the user's file had one."""
    def blank_before(text):
        m = re.search(rf"^{re.escape(key)}:", text, re.M)
        return m is not None and text[:m.start()].endswith("\n\n"), m
    had, _ = blank_before(before)
    has, m = blank_before(after)
    if had and not has and m is not None and m.start() > 0:
        return after[:m.start()] + "\n" + after[m.start():]
    return after
