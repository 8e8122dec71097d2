"""The compiled rendering law of one device and one rendered inertia: :class:`FastRenderer`.

Eq. (7)-(8) then (6) (and eq. 5-6 alone) from Python, one state or a batch, over the kernels of
:mod:`.kernels`; held to :func:`igen_cli.model.rendering.render` and
:func:`igen_cli.model.dynamics.inverse_dynamics` by the physics tests (every backend, every tree).
"""

from __future__ import annotations

import numba
import numpy as np

from ..rendering import DEFAULT_SINGULARITY_THRESHOLD, check_measure
from ..tree import RigidBodyTree
from ..jitcache import compiling, needs_compile
from . import specialise as _specialise
from .kernels import (_inverse_dynamics_one, _inverse_dynamics_rows, _render_one_out, _render_rows_out,
                      _scratch_size, _sr, _unpack)
from .layout import as_f64 as _f64
from .layout import pack as _pack
from .layout import stack_rows as _stack


_F64 = np.dtype(np.float64)
_empty = np.empty


def _f64_c(a, ndim):
    """True when ``a`` is what the Python-facing kernels are compiled for: a C-contiguous,
    writeable float64 ``ndarray`` of ``ndim`` dimensions (any lengths: the kernels check them)."""
    if type(a) is not np.ndarray or a.dtype is not _F64 or a.ndim != ndim:
        return False
    f = a.flags
    return f.c_contiguous and f.writeable


def _strict(slot, kernel, args, ndim, group="render"):
    """Call ``kernel(*args)`` behind the checks numba's dispatcher makes (``TypeError`` unless the
    four state arrays ``args[2:6]`` pass :func:`_f64_c`): the first call, which then compiles (or
    loads from the cache) exactly this one signature, disables any other and puts the dispatcher
    itself in ``slot`` (its type check, in C, is ~1 us cheaper than four checks in Python); and the
    kernel run as Python (``NUMBA_DISABLE_JIT``), where ``slot`` keeps this checked call."""
    if not all(_f64_c(a, ndim) for a in args[2:6]):
        raise TypeError(f"{getattr(kernel, '__name__', 'kernel')}: C-contiguous writeable float64 arrays only")
    if hasattr(kernel, "disable_compile"):
        with compiling((kernel,), group):
            kernel.compile(tuple(numba.typeof(a) for a in args))
        kernel.disable_compile()    # from now on the dispatcher refuses other types: FastRenderer converts
        slot[0] = kernel
    return kernel(*args)


_LAW_KERNELS = (_render_one_out, _render_rows_out)
"""The generic law's entries (``render_one``, ``render_batch`` of a tree without a specialised kernel)."""
_ID_KERNELS = (_inverse_dynamics_rows, _inverse_dynamics_one)
_RENDER_KERNELS = _LAW_KERNELS + _ID_KERNELS
"""The kernels :meth:`FastRenderer.warmup` compiles (or loads): the compile notice's "render" group.
Not ``kernels._render_one`` (the NRT entry returning one array): no command calls it (the ODE calls
``_packed_law_rows``, the compiled bench ``_render_one_into``), and each entry point inlining the law
loop costs cold compile time: ~3 s CPU of the group's 12 s went to ``_render_one``."""

_ONE = [lambda *args: _strict(_ONE, _render_one_out, args, 1)]
"""The kernel :meth:`FastRenderer.render_one` calls: :func:`.kernels._render_one_out` (see :func:`_strict`)."""
_ROWS = [lambda *args: _strict(_ROWS, _render_rows_out, args, 2)]
"""The kernel :meth:`FastRenderer.render_batch` calls: :func:`.kernels._render_rows_out` (see :func:`_strict`)."""


def _slots(spec):
    """``(one, rows)``: the slots :meth:`FastRenderer.render_one` and ``render_batch`` call, the
    generic kernels' (:data:`_ONE`, :data:`_ROWS`) or those of a :class:`.specialise.Specialised`
    tree (made once per specialisation, each a :func:`_strict` slot of its own)."""
    if spec is None:
        return _ONE, _ROWS
    slots = getattr(spec, "slots", None)
    if slots is None:
        one, rows = [None], [None]
        one[0] = _tree_call(one, spec.one, _ONE, 1)
        rows[0] = _tree_call(rows, spec.rows, _ROWS, 2)
        slots = spec.slots = (one, rows)
    return slots


def _tree_call(slot, kernel, generic, ndim):
    """A specialised kernel's first call (:func:`_strict`); should numba refuse the generated code,
    the slot falls back to the generic kernel (``generic``), said once
    (:func:`.specialise.failed`). ``TypeError`` (a layout the kernels do not take) passes through,
    as for the generic kernel."""
    def call(*args):
        try:
            return _strict(slot, kernel, args, ndim, "tree")
        except TypeError:
            raise
        except Exception as exc:  # noqa: BLE001 - the generated code's, not the caller's
            _specialise.failed(exc)
            slot[0] = generic[0]
            return slot[0](*args)
    return call


_WARMED = False
"""Whether :meth:`FastRenderer.warmup` has run in this process (the inverse-dynamics kernels loaded
or compiled, and the law's of that renderer)."""
_LAW_WARMED = False
"""Whether the generic law entries (:data:`_LAW_KERNELS`) have been warmed in this process."""


class FastRenderer:
    """The rendering law (eq. 7-8, then 6) of one device and one rendered inertia, compiled.

    Results agree with :func:`igen_cli.model.rendering.render` to rounding.

    Parameters
    ----------
    tree : RigidBodyTree
        Any device.
    inertia_a : array_like, shape (3, 3)
        The inertia to render, frame coordinates, kg m^2 (fixed per instance).
    threshold : float or None
        The singularity threshold on ``sigma_min / sigma_max`` of M12; ``None`` disables the check
        (the measure is returned and the accelerations may be non-finite).
    sr_threshold, sr_damping : float
        The singularity-robust inverse (:mod:`igen_cli.model.rendering`), packed at the end of
        ``tf`` so that every kernel taking the packed tree (the bench's reference step) uses it;
        ``0`` (default): the exact eq. (8).
    ns_gain, ns_damping : float
        The null-space motion of a redundant device (:mod:`igen_cli.model.rendering`), packed after
        them; ``0`` (default): off.
    specialise : bool
        :meth:`render_one` and :meth:`render_batch` through the kernel generated for this tree's
        structure (:mod:`.specialise`: the generic law unrolled, ~5x faster a state in a batch), or,
        ``False`` or for a tree the generator does not handle, the generic kernel. Resolved on the
        first call (or :meth:`warmup`); the generated kernel compiles once per tree structure and
        is cached on disk. :attr:`specialised` tells which (``None``: generic).

    Raises
    ------
    ValueError
        When ``inertia_a`` is not 3x3.
    """

    def __init__(self, tree: RigidBodyTree, inertia_a,
                 threshold: float | None = DEFAULT_SINGULARITY_THRESHOLD, sr_threshold: float = 0.0,
                 sr_damping: float = 0.0, ns_gain: float = 0.0, ns_damping: float = 0.0,
                 specialise: bool = True):
        Ia = np.array(inertia_a, dtype=np.float64)
        if Ia.shape != (3, 3):
            raise ValueError(f"inertia_a: expected a 3x3 matrix, got shape {Ia.shape}")
        self.tree = tree
        Ia.setflags(write=False)
        self.inertia_a = Ia                     # baked into the packed tree: fixed per instance
        self.threshold = None if threshold is None else float(threshold)
        self.n = tree.n_motors
        self.nb = len(tree.bodies)
        if not (sr_threshold >= 0 and sr_damping >= 0):
            raise ValueError(f"sr_threshold and sr_damping must be >= 0, got {sr_threshold!r}, {sr_damping!r}")
        if not (ns_gain >= 0 and ns_damping >= 0):
            raise ValueError(f"ns_gain and ns_damping must be >= 0, got {ns_gain!r}, {ns_damping!r}")
        self.sr = (float(sr_threshold), float(sr_damping), float(ns_gain), float(ns_damping))
        self._ti, self._tf = _pack(tree, Ia, self.sr)
        *self._tree_args, self._Ia = getattr(_unpack, "py_func", _unpack)(self._ti, self._tf)  # a plain function under NUMBA_DISABLE_JIT
        self._sr = getattr(_sr, "py_func", _sr)(self._ti, self._tf)
        self._tree_args = tuple(self._tree_args)
        self._buf = np.zeros(_scratch_size(self.nb, self.n + 3))
        self._lane = np.zeros(7 + self.n)      # render_one's measure, Gram entries and gradient
        self._specialise = bool(specialise)
        self.specialised = None                # the .specialise.Specialised kernels once resolved (None: generic)
        self._one = [self._resolve_one]        # render_one's and render_batch's slots, resolved on first use
        self._rows = [self._resolve_rows]

    def _resolve(self):
        """Choose this instance's kernels: the tree's specialised ones, else the generic. The
        generated kernel bakes the packed tree's structure (zeros, unit axes and ratios, signs):
        whoever changes ``_tf`` in place afterwards (a test corrupting the model on purpose) must
        call this again."""
        spec = _specialise.specialised(self._ti, self._tf, self.n) if self._specialise else None
        self.specialised = spec
        self._one, self._rows = _slots(spec)

    def __getstate__(self):
        """Pickled (or copied) without its resolved kernels: a generated module's dispatchers live in
        this process only; the copy resolves its own on first use."""
        state = dict(self.__dict__)
        for key in ("specialised", "_one", "_rows"):
            state.pop(key, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.specialised = None
        self._one = [self._resolve_one]
        self._rows = [self._resolve_rows]

    def _resolve_one(self, *args):
        self._resolve()
        return self._one[0](*args)

    def _resolve_rows(self, *args):
        self._resolve()
        return self._rows[0](*args)

    @property
    def threshold(self):
        """The singularity threshold on ``sigma_min / sigma_max`` of M12 (``None``: no check)."""
        return self._threshold

    @threshold.setter
    def threshold(self, value):
        self._threshold = None if value is None else float(value)
        self._thr = -0.5 if value is None else self._threshold     # render_one: one comparison (NaN fails it)

    def render_one(self, q, omega_B, q_dot, domega_B):
        """Eq. (7)-(8), (6) at one state.

        Parameters
        ----------
        q, q_dot : array_like, shape (n,)
            Motor coordinates (rad) and rates (rad/s).
        omega_B, domega_B : array_like, shape (3,)
            The frame's angular velocity and acceleration, frame coordinates.

        Returns
        -------
        q_ddot : ndarray, shape (n,)
            Motor accelerations, eq. (8), rad/s^2.
        tau_m : ndarray, shape (n,)
            Motor torques, eq. (6), N m.
        tau_des : ndarray, shape (3,)
            The torque the user must feel, eq. (7), N m.
        measure : float
            ``sigma_min / sigma_max`` of M12.


        Raises :class:`~igen_cli.errors.SingularityError` when ``measure < threshold``. Not
        re-entrant: the instance's scratch buffer is shared (use one instance per thread)."""
        try:        # the fast path: numba's dispatcher checks the types (no other signature compiles)
            q_ddot, tau_m, tau_des = _empty(self.n), _empty(self.n), _empty(3)
            measure = self._one[0](self._ti, self._tf, q, omega_B, q_dot, domega_B, self._buf, self._lane,
                                   q_ddot, tau_m, tau_des)
        except TypeError:   # not C-contiguous writeable float64 1-D arrays: convert, then the same kernel
            q, omega_B, q_dot, domega_B = _f64(q), _f64(omega_B), _f64(q_dot), _f64(domega_B)
            measure = self._one[0](self._ti, self._tf, q, omega_B, q_dot, domega_B, self._buf, self._lane,
                                   q_ddot, tau_m, tau_des) if q.ndim == q_dot.ndim == omega_B.ndim == domega_B.ndim == 1 else -1.0
        if not measure >= self._thr:        # one comparison on the common path
            if measure == -1.0:
                n = self.n
                raise ValueError(f"render_one: expected q, q_dot of shape ({n},) and omega_B, domega_B of "
                                 f"shape (3,), got {np.shape(q)}, {np.shape(omega_B)}, {np.shape(q_dot)}, "
                                 f"{np.shape(domega_B)}")
            if self.threshold is not None:
                check_measure(measure, self.threshold, q)
        return q_ddot, tau_m, tau_des, measure

    def render_batch(self, q, omega_B, q_dot, domega_B):
        """:meth:`render_one` over a batch: ``q (B, n), omega_B (B, 3), q_dot (B, n),
        domega_B (B, 3)`` (any common leading shape) -> results with that leading shape.

        Raises :class:`~igen_cli.errors.SingularityError` naming the first state below threshold."""
        n = self.n
        lead = None
        try:        # the fast path: rows already (C-contiguous writeable float64 (B, k)), numba's type check
            B = q.shape[0]
            outs = (_empty(n), _empty((B, 6)), _empty((B, n)), _empty((B, n)), _empty((B, 3)), _empty(B))
            Q, W, QD, DW = q, omega_B, q_dot, domega_B
            bad = self._rows[0](self._ti, self._tf, q, omega_B, q_dot, domega_B, self._buf, *outs, self._thr)
        except (TypeError, AttributeError, IndexError):
            bad = -2
        if bad == -2:   # any other layout or leading shape: checked, converted to rows (copies), the same kernel
            lead, (Q, W, QD, DW) = _stack("render_batch", (q, n, "q"), (omega_B, 3, "omega_B"),
                                          (q_dot, n, "q_dot"), (domega_B, 3, "domega_B"))
            B = Q.shape[0]
            outs = (_empty(n), _empty((B, 6)), _empty((B, n)), _empty((B, n)), _empty((B, 3)), _empty(B))
            bad = self._rows[0](self._ti, self._tf, Q, W, QD, DW, self._buf, *outs, self._thr) if B else -1
        q_ddot, tau_m, tau_des, measure = outs[2:]
        if bad >= 0 and self.threshold is not None:
            check_measure(measure, self.threshold, Q)      # names the first state below it (row bad)
        if lead is None:
            return q_ddot, tau_m, tau_des, measure
        return (q_ddot.reshape(lead + (n,)), tau_m.reshape(lead + (n,)), tau_des.reshape(lead + (3,)),
                measure.reshape(lead))

    def inverse_dynamics_one(self, q, omega_B, q_dot, domega_B, q_ddot):
        """Eq. (5) and (6) at one state: ``tau (3 + n,) = [tau_a, tau_m]`` (a fresh array), as
        :meth:`inverse_dynamics_batch` of one row with a quarter of its call overhead (~2 us)."""
        q, omega_B, q_dot, domega_B, q_ddot = _f64(q), _f64(omega_B), _f64(q_dot), _f64(domega_B), _f64(q_ddot)
        n = self.n
        if q.shape != (n,) or q_dot.shape != (n,) or q_ddot.shape != (n,) or omega_B.shape != (3,) \
                or domega_B.shape != (3,):
            raise ValueError(f"inverse_dynamics_one: expected q, q_dot, q_ddot of shape ({n},) and omega_B, "
                             f"domega_B of shape (3,), got {q.shape}, {q_dot.shape}, {q_ddot.shape}, "
                             f"{omega_B.shape}, {domega_B.shape}")
        return _inverse_dynamics_one(self._ti, self._tf, q, omega_B, q_dot, domega_B, q_ddot, self._buf)

    def inverse_dynamics_batch(self, q, omega_B, q_dot, domega_B, q_ddot):
        """Eq. (5) and (6) for a batch, as :func:`igen_cli.model.dynamics.inverse_dynamics`
        (independent of ``inertia_a``).

        Parameters
        ----------
        q, q_dot, q_ddot : array_like, shape (..., n)
            Motor coordinates, rates and accelerations.
        omega_B, domega_B : array_like, shape (..., 3)
            The frame's angular velocity and acceleration, frame coordinates.

        Returns
        -------
        ndarray, shape (..., 3 + n)
            ``[tau_a, tau_m]``, N m.
        """
        n = self.n
        lead, (Q, W, QD, DW, QDD) = _stack(
            "inverse_dynamics_batch", (q, n, "q"), (omega_B, 3, "omega_B"), (q_dot, n, "q_dot"),
            (domega_B, 3, "domega_B"), (q_ddot, n, "q_ddot"))
        tau = np.empty((Q.shape[0], n + 3))
        _inverse_dynamics_rows(*self._tree_args, Q, W, QD, DW, QDD, self._buf, tau)
        return tau.reshape(lead + (n + 3,))

    def warmup(self):
        """Compile every kernel this instance calls that is not in numba's cache yet, now (under the
        compile notice, before any timing); returns ``self``. A kernel already cached is left to
        load on its first call: a command that never calls it (``--washout auto`` calls neither
        ``render_one`` nor ``inverse_dynamics_one``) does not pay its ~8 ms load. The kernels are
        the process's (a specialised one its tree structure's), not the instance's: once warmed
        this returns at once (a sweep builds a renderer per point)."""
        global _WARMED, _LAW_WARMED
        if self._rows[0] == self._resolve_rows:
            self._resolve()
        spec = self.specialised
        law = not (_LAW_WARMED if spec is None else getattr(spec, "warm", False))
        if _WARMED and not law:
            return self
        z, z3 = np.zeros(self.n), np.zeros(3)
        thr, self.threshold = self.threshold, None
        try:
            one = lambda: self.render_one(z, z3, z, z3)                           # noqa: E731
            rows = lambda: self.render_batch(z[None], z3[None], z[None], z3[None])  # noqa: E731
            calls = {_inverse_dynamics_rows: lambda: self.inverse_dynamics_batch(z[None], z3[None], z[None],
                                                                                 z3[None], z[None]),
                     _inverse_dynamics_one: lambda: self.inverse_dynamics_one(z, z3, z, z3, z),
                     _render_one_out: one, _render_rows_out: rows}
            generic = (() if _WARMED else _ID_KERNELS) + (_LAW_KERNELS if spec is None and law else ())
            due = [d for d in generic if needs_compile((d,))]
            if due:
                with compiling(due, "render"):
                    for d in due:
                        calls[d]()
            if spec is not None and law:
                due = [(d, call) for d, call in zip(spec.dispatchers, (rows, one)) if needs_compile((d,))]
                if due:
                    with compiling([d for d, _ in due], "tree"):
                        for _, call in due:
                            call()
        finally:
            self.threshold = thr
        _WARMED = True
        if spec is None:
            _LAW_WARMED = True
        else:
            spec.warm = True
        return self

    def kernels(self):
        """The compiled dispatchers this instance calls (what :meth:`warmup` makes ready; the
        compile notice's question, :func:`igen_cli.model.jitcache.needs_compile`)."""
        if self._rows[0] == self._resolve_rows:
            self._resolve()
        return _ID_KERNELS + (_LAW_KERNELS if self.specialised is None else self.specialised.dispatchers)
