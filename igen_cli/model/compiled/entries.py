"""The tree kernels the compiled bench calls per tick, passed in as function pointers (issue 14).

Why: a tick of the simulated bench runs the tree's forward dynamics 9 times (the plant's two RK4
steps, the model observer), the rendering law 4 times (the reference step's RK4 stages) and eq.
(5)-(6) twice; through the generic kernels (:mod:`.kernels`, which read the tree's structure at run
time and keep every intermediate in the scratch) that was 85 % of the prototype's 10 us tick. The
kernels :mod:`.specialise` generates per tree structure (the same code unrolled) do a forward
dynamics 4-8x faster. But the bench's block (``bench/fastloop.py``) is one cached compiled function
for every device: compiling it per tree would cost its 25 s cold compile per device.

So the block takes the tree's kernels as *arguments*: numba first-class functions
(``FunctionType(signature)``, called indirectly: no inlining) made inside the compiled code from the
kernels' addresses, which the callers hand over as a small int64 array (:func:`tree_kernels`:
``[forward, inverse, law]``, two addresses each: numba's C wrapper and its own entry). The block
compiles once, cached like any other kernel, and runs any tree's kernels. Why addresses and not the
dispatchers themselves: numba types a dispatcher argument by its identity (a compilation per
process, nothing reused from the cache), and a tuple of them as a first-class function type, but
types and unboxes that tuple in Python at every call (~0.5 ms: the real-time Python loop calls the
controller's tick every millisecond); an int64 array costs what any array argument costs.

:func:`tree_kernels` hands out the kernels generated for a tree, or, where the generator does not
handle it, its trace or numba fails (said once, :func:`.specialise.failed`), or ``IGEN_SPECIALISE=0``,
the generic ones (the same signatures: one code path). The addresses are this process's: the
dispatchers they point into are kept alive here for the process's life (:data:`_KEPT`); the objects
holding an address array (the plant, the bench controller) drop it when pickled and resolve their
own on unpickling.

Entries (the generic function each one is, :data:`.specialise.BENCH_ENTRIES`):

* ``forward`` = :func:`.kernels.forward_rows`: ``(ti, tf, motor_inertia, Q, OMEGA, QDOT, TAU, buf, OUT)``;
* ``inverse`` = :func:`.kernels._packed_inverse_rows`: ``(ti, tf, Q, OMEGA, QDOT, DOMEGA, QDDOT, buf, TAU)``;
* ``law`` = :func:`.kernels._render_one_into`: ``(ti, tf, q, omega, q_dot, domega, buf, out)``, leaving
  the state's mass matrix in ``buf`` (read by :func:`.kernels._add_frame_torque`).

Arrays C-contiguous float64 (``ti`` int64), 2-D ones one row a state. In compiled code
``forward_of(k[0], k[1])(...)`` (``inverse_of``, ``law_of``) calls the kernel of the address pair
``k``; under ``NUMBA_DISABLE_JIT`` the "addresses" are keys of a table of Python functions and the
same code runs as Python.
"""

from __future__ import annotations

import threading

import numpy as np
from numba import types
from numba.core import cgutils
from numba.core import config as _numba_config
from numba.core.extending import intrinsic

from ..jitcache import compiling, njit
from . import specialise as _specialise
from .kernels import _JIT_NO_NRT, _packed_inverse_rows, _render_one_into, forward_rows

_I2 = types.int64[:, ::1]
_A1 = types.float64[::1]
_A2 = types.float64[:, ::1]
SIGNATURES = {
    "forward": types.void(_I2, _A1, _A1, _A2, _A2, _A2, _A2, _A1, _A2),
    "inverse": types.void(_I2, _A1, _A2, _A2, _A2, _A2, _A2, _A1, _A2),
    "law": types.void(_I2, _A1, _A1, _A1, _A1, _A1, _A1, _A1),
}
"""Each entry's one signature (numba types): what its first-class function type is made of."""
ENTRIES = ("forward", "inverse", "law")
"""The order of :func:`tree_kernels`' address pairs."""


def _forward(ti, tf, motor_inertia, Q, OMEGA, QDOT, TAU, buf, OUT):
    forward_rows(ti, tf, motor_inertia, Q, OMEGA, QDOT, TAU, buf, OUT)


def _inverse(ti, tf, Q, OMEGA, QDOT, DOMEGA, QDDOT, buf, TAU):
    _packed_inverse_rows(ti, tf, Q, OMEGA, QDOT, DOMEGA, QDDOT, buf, TAU)


def _law(ti, tf, q, omega, q_dot, domega, buf, out):
    _render_one_into(ti, tf, q, omega, q_dot, domega, buf, out)


GENERIC = {"forward": njit(**_JIT_NO_NRT)(_forward), "inverse": njit(**_JIT_NO_NRT)(_inverse),
           "law": njit(**_JIT_NO_NRT)(_law)}
"""The generic kernels as entries (a call each, inlined: the generic kernel's machine code),
compiled for their one signature on first need (:func:`_ready`)."""

_LOCK = threading.RLock()
_KEPT = {}
"""``{address pair: dispatcher}``: every kernel an address array points into, alive for the process
(and, under ``NUMBA_DISABLE_JIT``, the table the "addresses" are keys of)."""
_JIT = not _numba_config.DISABLE_JIT
_REFUSED = set()
"""Generated dispatchers numba refused to compile (tried once a process: the generic kernel after)."""


def _ready(dispatcher, entry, group):
    """``dispatcher`` compiled (or loaded from the cache) for ``entry``'s one signature, and no other."""
    if not _JIT or dispatcher.signatures:
        return dispatcher
    with _LOCK:
        if not dispatcher.signatures:
            with compiling((dispatcher,), group):
                dispatcher.compile(SIGNATURES[entry].args)
            dispatcher.disable_compile()
    return dispatcher


def _addresses(dispatcher, entry):
    """``(C wrapper, numba entry)`` addresses of ``dispatcher``'s one compiled signature (what numba
    itself puts in a first-class function value), ``dispatcher`` kept alive in :data:`_KEPT`."""
    if not _JIT:
        key = (id(dispatcher), id(dispatcher))
    else:
        cres = dispatcher.get_compile_result(SIGNATURES[entry])
        lib = cres.library
        key = (lib.get_pointer_to_function(cres.fndesc.llvm_cfunc_wrapper_name),
               lib.get_pointer_to_function(cres.fndesc.llvm_func_name))
        if not (key[0] and key[1]):
            raise RuntimeError(f"no address for the {entry} kernel")
    _KEPT[key] = dispatcher
    return key


def generic_dispatcher(entry):
    """The generic kernel of ``entry``, compiled for its signature."""
    return _ready(GENERIC[entry], entry, "bench")


def dispatcher(entry, ti, tf, n, specialise=True):
    """``entry``'s compiled kernel for the packed tree ``ti, tf`` (``n`` motors): the one generated
    for the tree's structure, else (the generator does not handle it, ``specialise`` false,
    ``IGEN_SPECIALISE=0``, or compiling the generated code failed: said once) the generic one.
    Compiles (or loads) it now, inside the compile notice (group ``bench-tree``; the generic ones
    group ``bench``)."""
    spec = _specialise.specialised_entry(entry, ti, tf, n) if specialise and _JIT else None
    if spec is not None and spec not in _REFUSED:
        try:
            return _ready(spec, entry, "bench-tree")
        except Exception as exc:  # noqa: BLE001 - the generated code's failure, not the caller's
            _REFUSED.add(spec)
            _specialise.failed(exc)
    return generic_dispatcher(entry)


def kernel(entry, ti, tf, n, specialise=True):
    """``entry``'s kernel for the packed tree (:func:`dispatcher`) as an address pair: an int64
    array ``(2,)`` for ``forward_of`` / ``inverse_of`` / ``law_of``."""
    return np.array(_addresses(dispatcher(entry, ti, tf, n, specialise), entry), dtype=np.int64)


def generic(entry):
    """The generic kernel of ``entry`` as an address pair (:func:`kernel`)."""
    return np.array(_addresses(generic_dispatcher(entry), entry), dtype=np.int64)


def tree_kernels(ti, tf, n, specialise=True):
    """``[forward, inverse, law]``: the packed tree's bench kernels (:func:`kernel`) as one int64
    array ``(6,)``, an address pair each (``tk[0:2]``, ``tk[2:4]``, ``tk[4:6]``): the argument ``tk``
    of the controller's tick (``bench/ctrlstep.py``) and of the bench's block."""
    return np.concatenate([kernel(e, ti, tf, n, specialise) for e in ENTRIES])


def which(k):
    """The dispatcher an address pair ``k`` points into (for tests and diagnostics)."""
    return _KEPT[(int(k[0]), int(k[1]))]


def _function_of(entry):
    """``f(c_addr, jit_addr)`` -> the first-class function of ``entry``'s signature at those addresses
    (compiled code: an intrinsic, no Python involved; cacheable, nothing dynamic is embedded)."""
    fnty = types.FunctionType(SIGNATURES[entry])
    if not _JIT:
        def table(c_addr, jit_addr):
            return _KEPT[(int(c_addr), int(jit_addr))]
        return table

    @intrinsic
    def function_of(typingctx, c_addr, jit_addr):
        if not (isinstance(c_addr, types.Integer) and isinstance(jit_addr, types.Integer)):
            return None

        def codegen(context, builder, signature, args):
            vp = context.get_value_type(types.voidptr)
            f = cgutils.create_struct_proxy(fnty)(context, builder)
            f.c_addr = builder.inttoptr(args[0], vp)
            f.py_addr = cgutils.get_null_value(vp)
            f.jit_addr = builder.inttoptr(args[1], vp)
            return f._getvalue()
        return fnty(c_addr, jit_addr), codegen
    return function_of


forward_of = _function_of("forward")
inverse_of = _function_of("inverse")
law_of = _function_of("law")
