"""Kernels specialised per device tree (issue 14, part 3): the generic rendering law, unrolled.

Why: the generic row loop (:func:`.kernels._law_loop`) reads the tree's structure (parents, motors,
kinds of body) from ``ti`` at run time and keeps every intermediate in the scratch ``buf``: about
0.6-0.9 us a DGG state in a compiled loop, where straight-line code with the quantities in registers
does ~0.06 us. This module makes that straight-line code *from the generic kernels themselves*:

* :func:`trace` runs the generic per-state Python source (``_law_loop`` with ``_kinematics``,
  ``_mass_matrix``, ``_newton_euler``, ``_law``: their ``py_func``, unchanged) on symbolic values.
  The tree's structure (``ti``: parents, motors, body kinds; sizes) is concrete, so every loop over
  bodies or speeds unrolls and every branch on structure is taken at trace time. The numbers of
  ``tf`` (masses, inertias, axes, ...) stay run-time reads, except the exact zeros (and the +-1 of
  the joint axes and gear ratios): those are constants, folded (``0 * x``, ``1 * x``, ``x + 0``).
  The scratch buffer becomes a set of local values (a register each); what the per-state code
  does not read back (dead stores) is not emitted.
* Branches of the generic code on a number (a body's mass ``!= 0``, the steering's ``sr > 0``) are
  decided by its sign, which is part of the specialisation's key (:func:`structure_key`). Any other
  decision on a value (a state-dependent branch) makes the trace fail: the tree keeps the generic
  kernel. The few per-state helpers with state-dependent branches (``_ldl3_solve``, ``_measure``,
  ``_sr_lambda2``) are called as they are (compiled), not traced.
* :func:`source` prints the trace as a numba function with the signature of
  :func:`.kernels._packed_rows` (``ti`` and ``buf`` unused), followed by the *source text* of the
  generic entry points ``_render_rows_out`` and ``_render_one_out``, which then call the specialised
  row function: the same checks, the same outputs, the same renderer code path.

Only validated numbers go into the source: integer indices of ``ti``/``tf`` and ``repr`` of floats
(the folded constants of ``tf`` and the literals of the kernels' own code). No name of a device,
body or motor (user input) is ever pasted; the source is compiled from the in-memory string, and
the file written next to it exists only for numba's on-disk cache (its index is keyed on the file's
stamp; its name is the SHA-256 of the source, which carries a hash of ``kernels.py`` and of this
module, so that an edit to either makes new files instead of stale machine code).

The bench's entries (:data:`BENCH_ENTRIES`: forward dynamics, inverse dynamics, the one-state law;
:func:`entry_source`) are traced the same way from their generic functions (``forward_rows``,
``_packed_inverse_rows``, ``_render_one_into``), one module each, and handed to the compiled bench as
function pointers (:mod:`.entries`). The Cholesky solve's pivot check is a select
(:func:`.kernels._pick`), which the trace emits as one: the forward dynamics has no other decision
on the state. A call with a non-finite input goes to the generic kernel (the folded ``0 * x`` would
drop its NaN; :data:`KEEP_NAN` says why that is not kept instead). Files of other generators are
pruned (:func:`prune`).

One copy of each algorithm: change the math in ``kernels.py`` (and the numpy reference first); the
specialised kernels follow on the next trace.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import os
import sys
import textwrap
import threading
import types

import numpy as np

from . import kernels

GENERATOR_VERSION = 1
"""Bumped on a change of the emitted code's shape (also covered by this module's hash)."""

KEEP_NAN = False
"""True: ``0 * x`` is folded to 0 only where ``x`` is a number of the tree (finite: checked at trace
time), kept where ``x`` depends on the state, so that a non-finite state gives the NaN the generic
kernel gives (``0 * inf``, ``0 * nan``). Measured (compiled loop, CPU): a forward dynamics 25-90 %
dearer (DGG 0.144 -> 0.287 us, prototype 0.234 -> 0.297, flywheels 0.064 -> 0.119), a law 12-75 %.
So off: the bench's entries instead hand a call with a non-finite input to the generic kernel
(:func:`entry_source`), the same NaN for the price of one sum over the inputs."""

MAX_BODIES = 16
"""Trees with more bodies keep the generic kernel (the unrolled code grows with bodies x depth)."""


class TraceError(Exception):
    """The generic code took a decision the structure does not fix (the tree keeps the generic kernel)."""


# --------------------------------------------------------------------------------------------------
# symbolic values


class _Sym:
    """A value of the trace: a constant (``const`` a float), a leaf (an input read) or an operation."""

    __slots__ = ("t", "id", "op", "args", "const", "leaf", "known", "state")

    def __init__(self, t, op, args=(), const=None, leaf=None, known=None):
        self.t, self.op, self.args, self.const, self.leaf, self.known = t, op, args, const, leaf, known
        # depends on the state (an input other than tf): may be non-finite at run time
        self.state = (leaf is not None and leaf[0] != "tf") or any(a.state for a in args)
        self.id = len(t.nodes)
        t.nodes.append(self)

    # arithmetic, folded where exact
    def __add__(self, o):
        return self.t.binop("+", self, o)

    def __radd__(self, o):
        return self.t.binop("+", o, self)

    def __sub__(self, o):
        return self.t.binop("-", self, o)

    def __rsub__(self, o):
        return self.t.binop("-", o, self)

    def __mul__(self, o):
        return self.t.binop("*", self, o)

    def __rmul__(self, o):
        return self.t.binop("*", o, self)

    def __truediv__(self, o):
        return self.t.binop("/", self, o)

    def __rtruediv__(self, o):
        return self.t.binop("/", o, self)

    def __neg__(self):
        return self.t.neg(self)

    def __pos__(self):
        return self

    # decisions: only on a leaf of tf against zero (its sign is part of the key)
    def _decide(self, o, cmp):
        if isinstance(o, _Sym):
            if o.const is None:
                raise TraceError("a comparison of two values")
            o = o.const
        v = self.const if self.const is not None else self.known
        if v is None or o != 0.0:
            raise TraceError("a branch on a value of the state")
        return cmp(v, o)

    def __gt__(self, o):
        return self._decide(o, lambda a, b: a > b)

    def __ge__(self, o):
        return self._decide(o, lambda a, b: a >= b)

    def __lt__(self, o):
        return self._decide(o, lambda a, b: a < b)

    def __le__(self, o):
        return self._decide(o, lambda a, b: a <= b)

    def __ne__(self, o):
        return self._decide(o, lambda a, b: a != b)

    def __eq__(self, o):
        return self._decide(o, lambda a, b: a == b)

    __hash__ = object.__hash__

    def __bool__(self):
        if self.const is not None:
            return bool(self.const)
        if self.known is not None:
            return bool(self.known)
        raise TraceError("a branch on a value of the state")

    # numpy's ufuncs on an object call the method of the same name
    def sin(self):
        return self.t.func("np.sin", self)

    def cos(self):
        return self.t.func("np.cos", self)

    def sqrt(self):
        return self.t.func("np.sqrt", self)


class _Trace:
    def __init__(self):
        self.nodes = []
        self.memo = {}
        self.consts = {}

    def c(self, v):
        v = float(v)
        key = (v, math.copysign(1.0, v)) if v == v else ("nan",)
        s = self.consts.get(key)
        if s is None:
            s = self.consts[key] = _Sym(self, "const", const=v)
        return s

    def leaf(self, name, known=None):
        return _Sym(self, "leaf", leaf=name, known=known)

    def wrap(self, x):
        if isinstance(x, _Sym):
            return x
        if isinstance(x, (bool, int, float, np.floating, np.integer)):
            return self.c(x)
        raise TraceError(f"an operand of type {type(x).__name__}")

    def _node(self, op, *args):
        key = (op,) + tuple(a.id for a in args)
        s = self.memo.get(key)
        if s is None:
            s = self.memo[key] = _Sym(self, op, args)
        return s

    def neg(self, a):
        a = self.wrap(a)
        if a.const is not None:
            return self.c(-a.const)
        if a.op == "neg":
            return a.args[0]
        return self._node("neg", a)

    def binop(self, op, a, b):
        a, b = self.wrap(a), self.wrap(b)
        ca, cb = a.const, b.const
        if ca is not None and cb is not None:
            if op == "/" and cb == 0.0:
                raise TraceError("a constant division by zero")
            return self.c({"+": ca + cb, "-": ca - cb, "*": ca * cb, "/": ca / cb if cb else 0.0}[op])
        # exact identities only (the generic code's result to the last bit, but for a non-finite
        # operand times a structural zero)
        if op == "+":
            if ca == 0.0:
                return b
            if cb == 0.0:
                return a
            if b.op == "neg":
                return self.binop("-", a, b.args[0])
            if a.op == "neg":
                return self.binop("-", b, a.args[0])
        elif op == "-":
            if cb == 0.0:
                return a
            if ca == 0.0:
                return self.neg(b)
            if b.op == "neg":
                return self.binop("+", a, b.args[0])
        elif op == "*":
            if (ca == 0.0 and not (KEEP_NAN and b.state)) or (cb == 0.0 and not (KEEP_NAN and a.state)):
                return self.c(0.0)
            if ca == 1.0:
                return b
            if cb == 1.0:
                return a
            if ca == -1.0:
                return self.neg(b)
            if cb == -1.0:
                return self.neg(a)
        elif op == "/":
            if cb == 1.0:
                return a
            if ca == 0.0 and b.known:       # 0 / (a non-zero number of tf)
                return self.c(0.0)
        return self._node(op, a, b)

    def func(self, name, *args):
        args = tuple(self.wrap(a) for a in args)
        if all(a.const is not None for a in args) and name in _PY_FUNCS:
            return self.c(_PY_FUNCS[name](*(a.const for a in args)))
        return self._node(("call", name), *args)

    def pick(self, c, a, b):
        """:func:`.kernels._pick`: ``a`` where ``c > 0`` else ``b``, a select (decided here when the
        sign of ``c`` is known: a constant, or a number of ``tf`` whose sign is in the key)."""
        c, a, b = self.wrap(c), self.wrap(a), self.wrap(b)
        v = c.const if c.const is not None else c.known
        if v is not None:
            return a if v > 0.0 else b
        if a is b:
            return a
        return self._node("pick", c, a, b)

    def call_tuple(self, name, n, args):
        call = self._node(("call", name), *(self.wrap(a) for a in args))
        return tuple(self._node(("item", i), call) for i in range(n))


_PY_FUNCS = {"np.sin": math.sin, "np.cos": math.cos, "np.sqrt": math.sqrt}


# --------------------------------------------------------------------------------------------------
# symbolic arrays: flat storage, C-order views


class _Store:
    """The flat storage behind a fake array: ``read(i)``/``write(i, v)``."""

    def __init__(self, t, name, size, kind, cols=None, reader=None):
        self.t, self.name, self.size, self.kind, self.cols, self.reader = t, name, size, kind, cols, reader
        self.vals = {}

    def read(self, i):
        if not 0 <= i < self.size:
            raise TraceError(f"{self.name}[{i}] out of bounds")
        v = self.vals.get(i)
        if v is None:
            if self.kind != "in":
                raise TraceError(f"{self.name}[{i}] read before written")
            v = self.vals[i] = self.reader(i)
        return v

    def write(self, i, v):
        if self.kind == "const":
            raise TraceError(f"{self.name} written")
        if not 0 <= i < self.size:
            raise TraceError(f"{self.name}[{i}] out of bounds")
        self.vals[i] = self.t.wrap(v)


class _Arr:
    """A C-contiguous view ``(store, offset, shape)`` with the indexing the kernels use."""

    def __init__(self, store, off, shape):
        self.store, self.off, self.shape = store, off, tuple(shape)

    @property
    def ndim(self):
        return len(self.shape)

    def _flat(self, idx):
        if not isinstance(idx, tuple):
            idx = (idx,)
        if len(idx) != len(self.shape):
            raise TraceError("partial indexing")
        o, stride = 0, 1
        for i, n in zip(reversed(idx), reversed(self.shape)):
            i = int(i)
            if not 0 <= i < n:
                raise TraceError("index out of bounds")
            o += i * stride
            stride *= n
        return self.off + o

    def _view(self, idx):
        if isinstance(idx, slice) and self.ndim == 1:
            start, stop, step = idx.indices(self.shape[0])
            if step != 1:
                raise TraceError("strided view")
            return _Arr(self.store, self.off + start, (max(0, stop - start),))
        if (isinstance(idx, tuple) and len(idx) == 2 and idx[0] is None and idx[1] == slice(None)
                and self.ndim == 1):
            return _Arr(self.store, self.off, (1, self.shape[0]))
        if isinstance(idx, (int, np.integer)) and self.ndim == 2:
            return _Arr(self.store, self.off + int(idx) * self.shape[1], (self.shape[1],))
        return None

    def __getitem__(self, idx):
        v = self._view(idx)
        if v is not None:
            return v
        return self.store.read(self._flat(idx))

    def __setitem__(self, idx, value):
        self.store.write(self._flat(idx), value)

    def reshape(self, shape):
        if int(np.prod(shape)) != int(np.prod(self.shape)):
            raise TraceError("reshape to another size")
        return _Arr(self.store, self.off, shape)


class _FakeNumpy:
    """``np`` inside the traced functions."""

    nan = float("nan")
    pi = math.pi

    @staticmethod
    def sin(x):
        return x.sin() if isinstance(x, _Sym) else math.sin(x)

    @staticmethod
    def cos(x):
        return x.cos() if isinstance(x, _Sym) else math.cos(x)

    @staticmethod
    def sqrt(x):
        return x.sqrt() if isinstance(x, _Sym) else math.sqrt(x)


# --------------------------------------------------------------------------------------------------
# the trace of the generic row loop's body


TRACED = ("_law_loop", "_kinematics", "_mass_matrix", "_newton_euler", "_law", "_gram", "_measure_of",
          "forward_rows", "_cholesky_solve", "_packed_inverse_rows", "_render_one_into", "_packed_rows",
          "_packed_measures")
"""The generic kernels run symbolically (their ``py_func``): the per-state law of ``_packed_rows``, and
the bench's entries (:data:`BENCH_ENTRIES`)."""
OPAQUE = {"_ldl3_solve": 3, "_measure": 1, "_sr_lambda2": 1}
"""Per-state helpers with branches on the state, called compiled from the generated code (name:
number of results)."""


def _traced_functions(t):
    """The generic kernels as plain Python functions whose globals see the fake ``np`` and the
    opaque helpers as call recorders."""
    g = dict(vars(kernels))
    g["np"] = _FakeNumpy

    def recorder(name, n):
        def rec(*args):
            flat = []
            for a in args:
                if isinstance(a, _Arr):        # an array argument (``sr``): a view of the packed tf
                    if a.store.name != "tf" or a.ndim != 1:
                        raise TraceError(f"{name}: an array argument other than a view of tf")
                    flat.append(("tfview", a.off, a.shape[0]))
                else:
                    flat.append(t.wrap(a))
            if any(isinstance(a, tuple) for a in flat):
                call = t._node(("call", name, tuple(a if isinstance(a, tuple) else None for a in flat)),
                               *(a for a in flat if not isinstance(a, tuple)))
                out = tuple(t._node(("item", i), call) for i in range(n)) if n > 1 else (call,)
            else:
                out = t.call_tuple(name, n, flat) if n > 1 else (t.func(name, *flat),)
            return out if n > 1 else out[0]
        return rec

    for name, n in OPAQUE.items():
        g[name] = recorder(name, n)
    g["_pick"] = t.pick
    for name in TRACED:
        f = getattr(kernels, name)
        f = getattr(f, "py_func", f)
        g[name] = types.FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__)
    return g


FOLD_ONES = ("ratio", "axis0")
"""Blocks of the packed ``tf`` whose +-1 entries are folded as constants (besides every exact zero)."""
DECIDED = ("mass", "steering")
"""Blocks of the packed ``tf`` on whose signs the generic code branches (a body's mass ``!= 0``, the
steering's gains ``> 0``): their signs are part of the key; a branch on any other number fails the
trace (the tree keeps the generic kernel)."""


def _blocks(nb):
    """``{block: slice}`` of the packed ``tf`` (``layout.pack``: ratio, mass, com0, inertia0, axis0,
    origin0, inertia_a, total mass, steering, [constant M])."""
    return {"ratio": slice(0, nb), "mass": slice(nb, 2 * nb), "axis0": slice(14 * nb, 17 * nb),
            "inertia_a": slice(20 * nb, 20 * nb + 9), "steering": slice(20 * nb + 10, 20 * nb + 14)}


KEPT = ("inertia_a",)
"""Blocks of the packed ``tf`` never folded, zeros included: the rendered inertia changes per use
(a sweep over it, ``singularity_measure``'s zero ``I_a``) and costs 9 reads a state; folding it
would compile a kernel per pattern and give two kernels of one tree measures apart in the last bits."""


def _folded(ti, tf):
    """``{index: value}`` of the constants of ``tf``: its exact zeros, the +-1 of the gear ratios
    and joint axes."""
    nb = ti.shape[1]
    kept = np.zeros(tf.shape[0], dtype=bool)
    for name in KEPT:
        kept[_blocks(nb)[name]] = True
    const = {int(i): 0.0 for i in np.flatnonzero((tf == 0.0) & ~kept)}
    for name in FOLD_ONES:
        sl = _blocks(nb)[name]
        seg = tf[sl]
        for i in np.flatnonzero(np.abs(seg) == 1.0):
            const[sl.start + int(i)] = float(seg[i])
    return const


def _decided(nb):
    """The indices of ``tf`` whose signs a trace may decide on (:data:`DECIDED`)."""
    blocks = _blocks(nb)
    return set(i for name in DECIDED for i in range(blocks[name].start, blocks[name].stop))


def structure_key(ti, tf):
    """What the specialised source depends on (bytes; cheap: asked once per renderer): ``ti``, the
    sizes, where ``tf`` is zero or (:data:`FOLD_ONES`) +-1, and the signs of :data:`DECIDED`."""
    nb = ti.shape[1]
    blocks = _blocks(nb)
    pattern = np.where(tf == 0.0, 0, 3).astype(np.int8)
    for name in FOLD_ONES:
        sl = blocks[name]
        pattern[sl] = np.where(tf[sl] == 1.0, 1, np.where(tf[sl] == -1.0, 2, pattern[sl]))
    for name in DECIDED:
        sl = blocks[name]
        pattern[sl] = np.where(pattern[sl] == 3, np.where(tf[sl] > 0.0, 4, 5), pattern[sl])
    for name in KEPT:
        pattern[blocks[name]] = 3
    return (ti.shape, np.ascontiguousarray(ti).tobytes(), pattern.tobytes())


def trace(ti, tf, n):
    """The symbolic outputs of one row of the generic loop ``_law_loop`` for the packed tree
    ``ti, tf`` with ``n`` motors: ``(trace, {(output, flat index): value})``.

    Raises :class:`TraceError` when the generic code decides on something the structure does not fix."""
    ti = np.asarray(ti, dtype=np.int64)
    tf = np.asarray(tf, dtype=np.float64)
    nb, N = ti.shape[1], n + 3
    if ti.shape[0] != 5 or nb < 1 or n < 1 or nb > MAX_BODIES:
        raise TraceError("not a tree the generator handles")
    if not np.all(np.isfinite(tf)):
        raise TraceError("non-finite numbers in the packed tree")
    t = _Trace()
    const = _folded(ti, tf)
    decided = _decided(nb)

    def tf_leaf(i):
        if i in const:
            return t.c(const[i])
        return t.leaf(("tf", i), known=float(np.sign(tf[i])) if i in decided else None)

    stores = {}

    def arr(name, shape, kind, reader=None):
        size = int(np.prod(shape))
        s = stores[name] = _Store(t, name, size, kind, cols=shape[-1], reader=reader)
        return _Arr(s, 0, shape)

    def in_reader(name, cols):
        return lambda i: t.leaf((name, i % cols))

    tfa = arr("tf", (tf.shape[0],), "in", tf_leaf)
    Q = arr("Q", (1, n), "in", in_reader("Q", n))
    W = arr("OMEGA", (1, 3), "in", in_reader("OMEGA", 3))
    QD = arr("QDOT", (1, n), "in", in_reader("QDOT", n))
    DW = arr("DOMEGA", (1, 3), "in", in_reader("DOMEGA", 3))
    buf = arr("buf", (getattr(kernels._scratch_size, "py_func", kernels._scratch_size)(nb, N),), "scratch")
    QDD = arr("Q_DDOT", (1, n), "out")
    TM = arr("TAU_M", (1, n), "out")
    TD = arr("TAU_DES", (1, 3), "out")
    GRAM = arr("GRAM", (1, 6), "out")
    GRAD = arr("GRAD", (n,), "out")
    g = _traced_functions(t)
    g["_law_loop"](ti, tfa, Q, W, QD, DW, buf, QDD, TM, TD, GRAM, GRAD, N, nb)
    outs = {}
    for name in ("Q_DDOT", "TAU_M", "TAU_DES", "GRAM"):
        s = stores[name]
        if len(s.vals) != s.size:
            raise TraceError(f"{name} not fully written")
        for i, v in s.vals.items():
            outs[(name, i)] = v
    for name in ("Q", "QDOT", "OMEGA", "DOMEGA"):      # inputs must end as they were read
        for i, v in stores[name].vals.items():
            if v.op != "leaf":
                raise TraceError(f"{name} left modified")
    return t, outs


# --------------------------------------------------------------------------------------------------
# the source


def _fmt_const(v):
    if v != v:
        return "np.nan"
    if math.isinf(v):
        return "np.inf" if v > 0 else "-np.inf"
    r = repr(float(v))
    return f"({r})" if v < 0 or r.startswith("-") else r


def _expr(s, ref):
    """The right-hand side of the operation node ``s`` (its operands named by ``ref``)."""
    op = s.op
    if op in ("+", "-", "*", "/"):
        return f"{ref(s.args[0])} {op} {ref(s.args[1])}"
    if op == "neg":
        return f"-{ref(s.args[0])}"
    if op == "pick":                    # kernels._pick: a select
        return f"({ref(s.args[1])} if {ref(s.args[0])} > 0.0 else {ref(s.args[2])})"
    if isinstance(op, tuple) and op[0] == "call":
        fname = op[1]
        if fname not in ("np.sin", "np.cos", "np.sqrt") and fname not in OPAQUE:
            raise TraceError("an unknown call")
        if len(op) == 3:            # with tf views among the arguments
            it = iter(s.args)
            parts = []
            for spec in op[2]:
                if spec is None:
                    parts.append(ref(next(it)))
                else:
                    _, off, ln = spec
                    parts.append(f"tf[{int(off)}:{int(off) + int(ln)}]")
            return f"{fname}({', '.join(parts)})"
        return f"{fname}({', '.join(ref(a) for a in s.args)})"
    if isinstance(op, tuple) and op[0] == "item":
        return f"{ref(s.args[0])}[{int(op[1])}]"
    raise TraceError(f"an unknown operation {op!r}")


def _emit(t, outs, n):
    """Lines of the per-row body and of the preamble (the tf reads, hoisted out of the row loop)."""
    live = set()
    stack = [v for v in outs.values()]
    while stack:
        s = stack.pop()
        if s.id in live:
            continue
        live.add(s.id)
        stack.extend(s.args)
    names = {}
    pre, body = [], []
    uses = {}
    for s in t.nodes:
        if s.id in live:
            for a in s.args:
                uses[a.id] = uses.get(a.id, 0) + 1

    def ref(s):
        if s.const is not None:
            return _fmt_const(s.const)
        return names[s.id]

    for s in t.nodes:
        if s.id not in live or s.const is not None:
            continue
        if s.op == "leaf":
            arr, i = s.leaf
            if arr == "tf":
                names[s.id] = f"f{int(i)}"
                pre.append(f"f{int(i)} = tf[{int(i)}]")
            else:
                nm = {"Q": "q", "OMEGA": "w", "QDOT": "qd", "DOMEGA": "dw"}[arr]
                names[s.id] = f"{nm}{int(i)}"
                body.append(f"{nm}{int(i)} = {arr}[k, {int(i)}]")
            continue
        nm = f"t{s.id}"
        names[s.id] = nm
        body.append(f"{nm} = {_expr(s, ref)}")
    for (name, i), v in sorted(outs.items(), key=lambda kv: kv[0]):
        body.append(f"{name}[k, {int(i)}] = {ref(v)}")
        if name == "GRAM":          # and as a column of the block's Gram entries (kernels._measures_of_columns)
            body.append(f"buf[{int(i)} * blk + k - k0] = {ref(v)}")
    return pre, body


_ROWS_SIGNATURE = "ti, tf, Q, OMEGA, QDOT, DOMEGA, buf, Q_DDOT, TAU_M, TAU_DES, MEASURE, GRAM, GRAD"
ENTRIES = ("_render_rows_out", "_render_one_out")
"""The generic entry points whose source is repeated in a specialised module, calling its rows."""


def _fingerprint():
    h = hashlib.sha256()
    for mod in (kernels, sys.modules[__name__]):
        with open(mod.__file__, "rb") as f:
            h.update(f.read())
    h.update(str(GENERATOR_VERSION).encode())
    import numba
    h.update(numba.__version__.encode())
    return h.hexdigest()[:16]


_FINGERPRINT = None


def source(ti, tf, n):
    """The specialised module's source for the packed tree ``ti, tf`` (``n`` motors): the row
    function ``_packed_rows`` (the generic one's signature and outputs; ``ti`` unused, ``buf``
    holding each block of states' Gram entries as columns for the vectorised measure,
    :func:`.kernels._measures_of_columns`) and the entries :data:`ENTRIES`."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        _FINGERPRINT = _fingerprint()
    t, outs = trace(ti, tf, n)
    pre, body = _emit(t, outs, n)
    nb = ti.shape[1]
    lines = [
        f'"""igen: the rendering law specialised for one tree structure (nb = {int(nb)}, n = {int(n)}).',
        "",
        "Generated by igen_cli.model.compiled.specialise from the generic kernels (kernels.py); do not edit.",
        f'generator {_FINGERPRINT}"""',
        "",
        "import numpy as np",
        "from igen_cli.model.jitcache import njit",
        "",
        "from igen_cli.model.compiled.kernels import _JIT_NO_NRT, _ldl3_solve, _measure, _measures_of_columns, "
        "_sr_lambda2",
        "",
        "",
        f"def _packed_rows({_ROWS_SIGNATURE}):",
    ]
    lines += ["    B = Q.shape[0]",
              "    blk = buf.shape[0] // 6            # states a block: their Gram entries as columns in buf",
              "    if blk < 1:                        # not the renderer's scratch: refuse, as _packed_law_rows",
              "        for k in range(B):",
              "            MEASURE[k] = np.nan",
              "            for i in range(Q.shape[1]):",
              "                Q_DDOT[k, i] = np.nan",
              "                TAU_M[k, i] = np.nan",
              "        return"]
    lines += ["    " + s for s in pre]
    lines += ["    for k0 in range(0, B, blk):",
              "        k1 = min(B, k0 + blk)",
              "        for k in range(k0, k1):"]
    lines += ["            " + s for s in body]
    lines += ["        _measures_of_columns(buf, blk, k1 - k0, MEASURE, k0)", "", ""]
    for name in ENTRIES:
        f = getattr(kernels, name)
        src = textwrap.dedent(inspect.getsource(getattr(f, "py_func", f)))
        lines += src.rstrip("\n").splitlines() + ["", ""]
    lines += ["_packed_rows = njit(**_JIT_NO_NRT)(_packed_rows)"]
    lines += [f"{name} = njit(**_JIT_NO_NRT)({name})" for name in ENTRIES]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------
# compile, load, cache


def source_dir():
    """Where the generated sources are written (numba's cache index sits next to them or under
    ``NUMBA_CACHE_DIR``): ``$NUMBA_CACHE_DIR/igen_trees``, else this package's
    ``__pycache__/igen_trees`` when writable, else the user's cache directory."""
    from numba.core import config
    if config.CACHE_DIR:
        return os.path.join(config.CACHE_DIR, "igen_trees")
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__", "igen_trees")
    try:
        os.makedirs(here, exist_ok=True)
        if os.access(here, os.W_OK):
            return here
    except OSError:
        pass
    from numba.misc.appdirs import AppDirs
    return os.path.join(AppDirs(appname="igen", appauthor=False).user_cache_dir, "igen_trees")


class Specialised:
    """A specialised module's entries (``rows``: ``_render_rows_out``, ``one``: ``_render_one_out``,
    ``packed_rows``) and its ``path``."""

    def __init__(self, path, namespace):
        self.path = path
        self.rows = namespace["_render_rows_out"]
        self.one = namespace["_render_one_out"]
        self.packed_rows = namespace["_packed_rows"]
        self.dispatchers = (self.rows, self.one)


_BY_KEY = {}
_BY_SOURCE = {}
_LOCK = threading.Lock()
ENABLED = os.environ.get("IGEN_SPECIALISE", "1") != "0"
"""``IGEN_SPECIALISE=0`` in the environment: every tree on the generic kernel."""


def _write(path, text):
    """``text`` at ``path`` unless already there. Never rewrites a file of the right content: its
    stamp keys numba's index, and processes starting together (pytest-xdist's workers, a sweep's
    pool) would otherwise make each other's cache stale. A new file appears whole (a temporary
    linked into place; a file of the same name is the same text: its name is the text's hash)."""
    exists = True
    try:
        with open(path, encoding="utf-8") as f:
            if f.read() == text:
                return
    except FileNotFoundError:
        exists = False
    except (OSError, UnicodeDecodeError):
        pass
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = f"{path}.{os.getpid()}.{threading.get_ident()}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    try:
        if exists:                      # there but not this text: a damaged file
            os.replace(tmp, path)
            return
        try:
            os.link(tmp, path)
        except FileExistsError:         # another process was first: the same text
            pass
        except OSError:                 # no hard links here
            os.replace(tmp, path)
            return
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


PRUNE_AGE_S = 600.0
"""A generated file of another generator (:func:`prune`) is removed once this old (s): a process of
another igen version sharing the directory (one ``NUMBA_CACHE_DIR``) writes its file and numba stats
it within seconds, never ten minutes later."""
_PRUNED = set()


def prune(directory, keep, now=None):
    """Remove the generated sources in ``directory`` that another generator wrote (their docstring's
    ``generator`` line is not ``keep``, :func:`_fingerprint`: an edit of ``kernels.py`` or of this
    module, or another numba), and numba's cache files beside them (``__pycache__/<name>.*``),
    when older than :data:`PRUNE_AGE_S`. Without it every edit left a file per tree and entry
    behind, never read again. Returns the names removed. Errors (a file gone meanwhile, a directory
    not ours to write) are skipped: pruning is housekeeping.

    ``now`` (s, the files' clock): by default the modification time of a stamp file written here
    first (``.igen_prune``), the file system's own now: the model ring reads no clock."""
    removed = []
    try:
        names = sorted(os.listdir(directory))
        if now is None:
            stamp = os.path.join(directory, ".igen_prune")
            with open(stamp, "w", encoding="utf-8") as f:
                f.write("the last prune of generated kernels (igen_cli.model.compiled.specialise.prune)\n")
            now = os.stat(stamp).st_mtime
    except OSError:
        return removed
    mark = f"generator {keep}"
    for name in names:
        if not (name.startswith("igen_tree_") and name.endswith(".py")):
            continue
        path = os.path.join(directory, name)
        try:
            if now - os.stat(path).st_mtime < PRUNE_AGE_S:
                continue
            with open(path, encoding="utf-8", errors="replace") as f:
                head = f.read(1024)
            if mark in head:
                continue
            os.remove(path)
        except OSError:
            continue
        removed.append(name)
        stem = name[:-3]
        cache = os.path.join(directory, "__pycache__")
        try:
            for c in os.listdir(cache):
                if c.startswith(stem + "."):
                    try:
                        os.remove(os.path.join(cache, c))
                    except OSError:
                        pass
        except OSError:
            pass
    return removed


def _load_namespace(text):
    """The namespace of the generated module ``text`` (executed once a process per text), its file
    written for numba's cache (:func:`_write`); the directory pruned of other generators' files
    once a process (:func:`prune`)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:24]
    hit = _BY_SOURCE.get(digest)
    if hit is not None:
        return hit
    directory = source_dir()
    if directory not in _PRUNED:
        _PRUNED.add(directory)
        prune(directory, _fingerprint())
    path = os.path.join(directory, f"igen_tree_{digest}.py")
    _write(path, text)
    modname = f"igen_cli.model.compiled._trees.t{digest}"
    mod = types.ModuleType(modname)
    mod.__file__ = path
    sys.modules[modname] = mod          # numba's cache locator imports nothing, but pickling wants it
    exec(compile(text, path, "exec"), mod.__dict__)     # our own text, not the file's
    hit = _BY_SOURCE[digest] = mod.__dict__
    return hit


def _load(text):
    ns = _load_namespace(text)
    spec = ns.get("_igen_specialised")
    if spec is None:
        spec = ns["_igen_specialised"] = Specialised(ns["__file__"], ns)
    return spec


def specialised(ti, tf, n):
    """The :class:`Specialised` kernels of the packed tree ``ti, tf`` (``n`` motors), or ``None``
    when the generator does not handle it (or :data:`ENABLED` is false). Compiles nothing: the
    dispatchers compile (or load from numba's cache) on their first call."""
    if not ENABLED:
        return None
    key = structure_key(ti, tf) + (int(n),)
    hit = _BY_KEY.get(key, False)
    if hit is not False:
        return hit
    with _LOCK:
        hit = _BY_KEY.get(key, False)
        if hit is not False:
            return hit
        try:
            hit = _load(source(ti, tf, n))
        except TraceError:
            hit = None
        except Exception as exc:  # noqa: BLE001 - a generator's failure is no user's: the generic kernel
            failed(exc)
            hit = None
        _BY_KEY[key] = hit
    return hit


# --------------------------------------------------------------------------------------------------
# the bench's entries: forward dynamics, inverse dynamics, the one-state law


BENCH_ENTRIES = ("forward", "inverse", "law")
"""The generic entries the compiled bench calls per tick (:mod:`.entries`), each generated per tree
from its own source: ``forward`` is :func:`.kernels.forward_rows` (the plant's RK4 stages, the model
observer), ``inverse`` :func:`.kernels._packed_inverse_rows` (eq. 5-6: the feed-forward and eq. 5's
model torque), ``law`` :func:`.kernels._render_one_into` (eq. 7, 8, 6 and the measure: the reference
step's four stages, the orbit hold) which also leaves the state's mass matrix in the scratch, as the
generic does, for :func:`.kernels._add_frame_torque`."""


def _entry_specs(entry, nb, n):
    """``(generic function, [(argument, shape, kind)], kept)`` of a bench entry: its array arguments
    after ``ti, tf`` in order, each ``in`` (read), ``out`` (written) or ``scratch``, with the
    one-state shapes it is traced on (a ``(1, m)`` argument is a row of a batch: the generated code
    loops over the rows, which the generic code computes independently), and ``kept``: the
    ``(argument, indices)`` of scratch its callers read afterwards."""
    N = n + 3
    S = getattr(kernels._scratch_size, "py_func", kernels._scratch_size)(nb, N)
    if entry == "forward":
        return "forward_rows", [("motor_inertia", (n,), "in"), ("Q", (1, n), "in"), ("OMEGA", (1, 3), "in"),
                                ("QDOT", (1, n), "in"), ("TAU", (1, N), "in"), ("buf", (S,), "scratch"),
                                ("OUT", (1, N), "out")], ()
    if entry == "inverse":
        return "_packed_inverse_rows", [("Q", (1, n), "in"), ("OMEGA", (1, 3), "in"), ("QDOT", (1, n), "in"),
                                        ("DOMEGA", (1, 3), "in"), ("QDDOT", (1, n), "in"), ("buf", (S,), "scratch"),
                                        ("TAU", (1, N), "out")], ()
    if entry == "law":
        oM = 70 * nb                      # the mass matrix in the scratch (kernels._views)
        return "_render_one_into", [("q", (n,), "in"), ("omega", (3,), "in"), ("q_dot", (n,), "in"),
                                    ("domega", (3,), "in"), ("buf", (S,), "scratch"), ("out", (3 * n + 10,), "out")], \
            (("buf", range(oM, oM + N * N)),)
    raise ValueError(f"no bench entry {entry!r}")


def trace_entry(entry, ti, tf, n):
    """The symbolic run of the generic bench entry ``entry`` (:data:`BENCH_ENTRIES`) for the packed
    tree ``ti, tf`` with ``n`` motors: ``(trace, specs, {(argument, flat index): value})``, the
    values every output (and kept scratch) holds at its end. Raises :class:`TraceError` as
    :func:`trace`."""
    ti = np.asarray(ti, dtype=np.int64)
    tf = np.asarray(tf, dtype=np.float64)
    nb = ti.shape[1]
    if ti.shape[0] != 5 or nb < 1 or n < 1 or nb > MAX_BODIES:
        raise TraceError("not a tree the generator handles")
    if not np.all(np.isfinite(tf)):
        raise TraceError("non-finite numbers in the packed tree")
    fname, specs, kept = _entry_specs(entry, nb, n)
    t = _Trace()
    const = _folded(ti, tf)
    decided = _decided(nb)

    def tf_leaf(i):
        if i in const:
            return t.c(const[i])
        return t.leaf(("tf", i), known=float(np.sign(tf[i])) if i in decided else None)

    def reader(name):
        return lambda i: t.leaf((name, i))

    stores, args = {}, []
    tfa = _Arr(_Store(t, "tf", tf.shape[0], "in", reader=tf_leaf), 0, (tf.shape[0],))
    for name, shape, kind in specs:
        size = int(np.prod(shape))
        st = stores[name] = _Store(t, name, size, kind, cols=shape[-1], reader=reader(name) if kind == "in" else None)
        args.append(_Arr(st, 0, shape))
    g = _traced_functions(t)
    g[fname](ti, tfa, *args)
    outs = {}
    for name, shape, kind in specs:
        st = stores[name]
        if kind == "out":
            for i, v in st.vals.items():
                outs[(name, i)] = v
        elif kind == "in":
            for i, v in st.vals.items():
                if v.op != "leaf" or v.leaf != (name, i):
                    raise TraceError(f"{name} left modified")
    for name, idx in kept:
        st = stores[name]
        for i in idx:
            if i not in st.vals:
                raise TraceError(f"{name}[{i}] kept but not written")
            outs[(name, i)] = st.vals[i]
    return t, specs, outs


def _emit_entry(t, specs, outs):
    """Lines of a bench entry's body (the tf reads first, then a loop over the rows when its
    arguments are rows of a batch)."""
    shapes = {name: shape for name, shape, _ in specs}
    rows = next((name for name, shape, kind in specs if len(shape) == 2), None)
    live = set()
    stack = list(outs.values())
    while stack:
        s = stack.pop()
        if s.id in live:
            continue
        live.add(s.id)
        stack.extend(s.args)
    names, pre, body = {}, [], []

    def ref(s):
        if s.const is not None:
            return _fmt_const(s.const)
        return names[s.id]

    def at(name, i):
        if name not in shapes:
            raise TraceError(f"an unknown array {name!r}")
        return f"{name}[k, {int(i)}]" if len(shapes[name]) == 2 else f"{name}[{int(i)}]"

    for s in t.nodes:
        if s.id not in live or s.const is not None:
            continue
        if s.op == "leaf":
            arr, i = s.leaf
            nm = names[s.id] = f"f{int(i)}" if arr == "tf" else f"x{s.id}"
            if arr == "tf":
                pre.append(f"{nm} = tf[{int(i)}]")
            elif len(shapes[arr]) == 1:        # not a row: read once
                pre.append(f"{nm} = {at(arr, i)}")
            else:
                body.append(f"{nm} = {at(arr, i)}")
            continue
        nm = names[s.id] = f"t{s.id}"
        body.append(f"{nm} = {_expr(s, ref)}")
    for (name, i), v in sorted(outs.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        body.append(f"{at(name, i)} = {ref(v)}")
    lines = ["    " + x for x in pre]
    if rows is None:
        lines += ["    " + x for x in body]
    else:
        lines += [f"    for k in range({rows}.shape[0]):"] + ["        " + x for x in body]
    return lines


def entry_source(entry, ti, tf, n):
    """The source of a module holding the bench entry ``entry`` (:data:`BENCH_ENTRIES`) generated for
    the packed tree ``ti, tf`` (``n`` motors): one function ``_entry`` with the generic entry's
    signature and outputs (the maths unrolled: to rounding, not bit for bit), compiled lazily.

    The trace folds ``0 * x`` to 0 (:data:`KEEP_NAN`), which the generic code computes: with a
    non-finite ``x`` (a diverged state) the generic result is NaN where the folded one may not be.
    So the entry first sums ``x * 0`` over its inputs and hands a call with any non-finite input to
    the generic kernel itself: a diverged run stops at the same tick, with the same values, as on
    the generic kernels."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        _FINGERPRINT = _fingerprint()
    t, specs, outs = trace_entry(entry, ti, tf, n)
    body = _emit_entry(t, specs, outs)
    nb = ti.shape[1]
    fname = _entry_specs(entry, nb, n)[0]
    lines = [
        f'"""igen: the bench\'s {entry} entry ({fname}) specialised for one tree structure '
        f'(nb = {int(nb)}, n = {int(n)}).',
        "",
        "Generated by igen_cli.model.compiled.specialise from the generic kernels (kernels.py); do not edit.",
        f'generator {_FINGERPRINT}"""',
        "",
        "import numpy as np",
        "from igen_cli.model.jitcache import njit",
        "",
        "from igen_cli.model.compiled.kernels import _JIT_NO_NRT, _ldl3_solve, _measure, _sr_lambda2",
        "",
        "",
        f"from igen_cli.model.compiled.kernels import {fname} as _generic",
        "",
        "",
        f"def _entry(ti, tf, {', '.join(name for name, _, _ in specs)}):",
        "    z = 0.0                            # NaN when an input is not finite (x * 0: NaN for inf, nan)",
    ]
    for name, shape, kind in specs:
        if kind != "in":
            continue
        if len(shape) == 2:
            lines += [f"    for r in range({name}.shape[0]):", f"        for c in range({name}.shape[1]):",
                      f"            z += {name}[r, c] * 0.0"]
        else:
            lines += [f"    for c in range({name}.shape[0]):", f"        z += {name}[c] * 0.0"]
    lines += ["    if z != 0.0:                       # the generic kernel's NaN and inf, exactly (folded 0 * x would drop them)",
              f"        _generic(ti, tf, {', '.join(name for name, _, _ in specs)})",
              "        return"]
    lines += body + ["", "", "_entry = njit(**_JIT_NO_NRT)(_entry)"]
    return "\n".join(lines) + "\n"


def specialised_entry(entry, ti, tf, n):
    """The lazily compiled dispatcher of the bench entry ``entry`` generated for the packed tree
    ``ti, tf`` (``n`` motors), or ``None`` when the generator does not handle it (or
    :data:`ENABLED` is false; a generator's failure other than a :class:`TraceError` is said once,
    :func:`failed`)."""
    if not ENABLED:
        return None
    key = structure_key(ti, tf) + (int(n), entry)
    hit = _BY_KEY.get(key, False)
    if hit is not False:
        return hit
    with _LOCK:
        hit = _BY_KEY.get(key, False)
        if hit is not False:
            return hit
        try:
            hit = _load_namespace(entry_source(entry, ti, tf, n))["_entry"]
        except TraceError:
            hit = None
        except Exception as exc:  # noqa: BLE001 - a generator's failure is no user's: the generic kernel
            failed(exc)
            hit = None
        _BY_KEY[key] = hit
    return hit


_FAILED = []


def failed(exc):
    """Say once a process that a specialised kernel could not be made (a cache directory not
    writable, a frozen install without ``kernels.py``'s source, a construct the tracer does not
    know, numba refusing the generated code): the tree keeps the generic kernel, the same results
    a few times slower."""
    if not _FAILED:
        import warnings
        warnings.warn(f"igen: no specialised rendering kernel ({type(exc).__name__}: {exc}); using the generic one",
                      RuntimeWarning, stacklevel=3)
    _FAILED.append(repr(exc))
