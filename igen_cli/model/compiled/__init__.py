"""The compiled backend: the rendering law (paper, eq. 5-8) and the dynamics, in numba.

Why it exists: the numpy path (``dynamics.py``, ``rendering.py``) is batched and readable but pays
numpy's per-call overhead on tiny arrays: one state of the DGG costs ~780 us, ~19 us per state in
a batch of 1000. That is too slow for a control loop or a simulation that evaluates the law at
every step. This module evaluates the same law in one numba kernel: ~1.2 us of CPU for one state
called from Python (call overhead included: numba's own type check, three fresh outputs; the
arithmetic is ~0.07 us in the kernel generated for the tree, ~0.5 us in the generic one) and
~0.07 us per state in a batch of 1000 (~0.65 us on the generic kernel; ``benchmarks/bench_render.py``
on the project's 2-CPU EPYC VM, numba 0.68, ``docs/performance.md``; the offset-mass prototype,
4 motors: ~1.3 us and ~0.14 us). The same law through
Pinocchio's or MuJoCo's Python bindings, written lean, costs ~21-25 us a state on that machine.

The numpy path is the *reference*: ``tests/test_fast_kernel.py`` holds this kernel to it at 1e-12
(relative, per state) on random states of every tree, and every physics oracle (sympy derivation,
Pinocchio, energy and momentum laws, rendering law, singularity) runs on both backends through
:mod:`igen_cli.model.backend`. Change the math there first, then here.

Modules, one concern each: :mod:`.layout` (packing the tree, shaping the state rows),
:mod:`.kernels` (every compiled function, in one file for numba's cache), :mod:`.specialise` (the
law's row loop generated per tree structure from those kernels), :mod:`.renderer`
(:class:`FastRenderer`) and :mod:`.forward` (:class:`FastDynamics`, :class:`ForwardKernel`).
``igen_cli.model.fast`` re-exports the public names.

``FastRenderer.render_one`` and ``render_batch`` run, for every tree the generator handles (all the
built-in ones), a kernel generated for the tree's structure (issue 14 part 3): the generic row loop
``kernels._law_loop`` executed on symbolic values with the structure (parents, motors, kinds of
body, sizes, exact zeros and unit axes) concrete, printed as straight-line numba source, compiled
once per structure and cached on disk. DGG, B = 1000: ~0.07 us a state (the generic loop ~0.65);
``render_one`` ~1.2 us from Python. The generic loop stays: the compiled integrator (by size, below),
the compiled bench and trees the generator does not handle run it, and the tests hold the generated
kernels to it and to every oracle.

Same math, no per-concept code. Everything is in frame coordinates B, as in ``dynamics``:

* kinematics: products of exponentials down ``parent``; joint angle = ``ratio * q[motor_index]``
  (the ``coupling``), so several joints may share a motor;
* mass matrix: eq. (2)'s ``sum_b Jw_b^T I_b Jw_b + m_b Jv_b^T Jv_b - P^T P / m`` (translational
  energy about the fixed system centre of mass, ``P = sum_b m_b Jv_b``). The Jacobian columns of a
  joint are a unit twist (axis ``a``, point ``o``), so the sum over the bodies below a joint is
  grouped into that subtree's composite inertia (mass, first moment, inertia about the frame origin)
  once, the composite-rigid-body grouping Pinocchio's ``crba`` uses: the same sum, evaluated in
  O(depth) per column instead of O(bodies x columns^2). ``ancestors`` is the walk up ``parent``;
* velocity terms ``b`` (eq. 5-6 at zero accelerations) and :meth:`FastRenderer.inverse_dynamics_batch`:
  the Newton-Euler recursion of ``dynamics.inverse_dynamics`` (accelerations down the tree, the
  frame-origin acceleration that keeps the centre of mass fixed, d'Alembert wrenches), the
  projection on the partial velocities done as a sweep of subtree wrench sums back up the tree;
* the law, as ``rendering.render``::

      q_ddot = M12^T (M12 M12^T)^-1 [tau_des - M11 Omega_dot - b_a]       (eq. 7-8, minimum norm)
      tau_m  = M21 Omega_dot + M22 q_ddot + b_m                          (eq. 6)

  ``(M12 M12^T)^-1 rhs`` by an LDL^T solve (NaN once a pivot is not positive, where the reference's
  ``V diag(1/lambda) V^T`` gives non-finite values too); the singularity measure
  ``sqrt(lambda_min / lambda_max) = sigma_min/sigma_max`` of ``M12`` from the eigenvalues of
  ``M12 M12^T``, as ``rendering.gram_inverse``, by a closed-form symmetric 3x3 eigensolve accurate
  to rounding times the matrix norm (LAPACK's ``eigh`` guarantee) also for repeated eigenvalues.
  Any number of motors (the offset-mass prototype's four) goes the same way. The singularity
  check itself is ``rendering.check_measure``, called by the Python wrappers.

The kernels compile on first use with ``cache=True``: ~7 s once on that machine, then ~0.3 s to
load the machine code from ``__pycache__`` in later processes. The wrappers hand them C-contiguous,
writeable float64 arrays only, so each kernel is compiled for exactly one signature; the two that
:class:`FastRenderer` calls with the caller's arrays (``_render_one_out``, ``_render_rows_out``)
then refuse any other (``renderer._strict``), and the wrapper converts on that ``TypeError``.

A :class:`FastRenderer` owns a scratch buffer: do not share one instance between threads (make one
per thread; they are cheap).
"""

from .forward import FastDynamics, ForwardKernel
from .kernels import forward_rows
from .renderer import FastRenderer

__all__ = ["FastRenderer", "FastDynamics", "ForwardKernel", "forward_rows"]
