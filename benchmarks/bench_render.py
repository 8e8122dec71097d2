"""Cost of one evaluation of the rendering law (mass matrix, velocity terms, solve of eq. 8).

    python benchmarks/bench_render.py [--quick]

For the paper's DGG (section II-A parameters, massless gimbals) it times, per state, median of
repeated ``time.perf_counter`` runs, in microseconds:

* igen's numpy reference (``rendering.render``: M from Jacobians, Newton-Euler bias, eq. 8 and 6),
  one state and batched;
* igen's numba kernel (``FastRenderer``, through the kernel generated for the tree,
  ``compiled.specialise``): one state from Python (call overhead included) and batches of 1, 100
  and 1000 states; the row loops alone in a compiled loop (generated, generic, by size);
* the offset-mass prototype (``devices/prototype.yaml``: 4 motors, offset centres of mass, the
  pseudo-inverse) through the same two paths;
* peers on this machine, written lean, computing the same q_ddot: Pinocchio's Python bindings
  (``crba`` + ``nonLinearEffects`` on a free-flyer model with the base linear velocity that holds
  the centre of mass still, then eq. 8 from the base rows) and MuJoCo's (``mj_crb``/``mj_fullM`` +
  ``mj_rne`` on an MJCF model built here, same elimination). Skipped with a message when the
  package is not importable.

Then a correctness cross-check: the peers' q_ddot against igen's on random states, and Pinocchio's
``rnea`` with the solved accelerations returning the user's pure couple tau_des.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numba  # noqa: E402
from peers import MujocoLaw, PinocchioLaw  # noqa: E402

from igen_cli.device import builtin_devices, load_device  # noqa: E402
from igen_cli.model import rendering  # noqa: E402
from igen_cli.model.compiled.kernels import _render_one  # noqa: E402
from igen_cli.model.fast import FastRenderer  # noqa: E402
from igen_plugins.dgg import DoubleGimbalGyroscope  # noqa: E402

DGG_PARAMS = {"frame": {"mass_kg": 0.271, "inertia_kg_m2": [1.882e-3] * 3},
              "flywheel": {"mass_kg": 0.204, "inertia_kg_m2": [0.286e-3, 0.286e-3, 0.570e-3]}}
INERTIA_A = np.diag([4.0e-3, 5.0e-3, 6.0e-3])     # the inertia to render
TARGETS = {"one": 2.0, "batch1000": 0.1}           # us, issue 14 (part 3)


# --------------------------------------------------------------------------------------------------
# timing


def timed(fn, per_call_states=1, number=None, repeat=15, budget=0.25):
    """``(median, min, CPU median)`` microseconds per state of ``fn()`` over ``repeat`` runs of
    ``number`` calls: wall clock (``perf_counter``) and this thread's CPU time (``thread_time``,
    which a shared machine's preemption does not inflate; its cache and memory contention it does)."""
    fn()
    if number is None:                      # calibrate: one run takes about budget / repeat
        t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < 0.02:
            fn()
            k += 1
        per = (time.perf_counter() - t0) / k
        number = max(1, int(budget / repeat / per))
    runs, cpu = [], []
    for _ in range(repeat):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        t1 = time.perf_counter()
        cpu.append((time.thread_time() - c0) / number / per_call_states * 1e6)
        runs.append((t1 - t0) / number / per_call_states * 1e6)
    return statistics.median(runs), min(runs), statistics.median(cpu)


def kernel_loop_ns(fr, q, w, qd, dw, reps=20):
    """CPU microseconds a state of the row kernel on the 1000 states in a compiled loop (no call from
    Python): ``kernels._packed_rows`` (``render_batch``'s: the loop with the sizes at run time) and
    ``kernels._packed_law_rows`` + ``_packed_measures`` (the compiled integrator's law, the same loop
    with the sizes of ``kernels.SPECIALISED_SIZES`` as constants, plus the measure): what the
    specialisation by size gives, and would give ``render_batch``."""
    from numba import njit

    from igen_cli.model.compiled import specialise
    from igen_cli.model.compiled.kernels import _packed_law_rows, _packed_measures, _packed_rows, sized_for

    @njit(_nrt=False)
    def loop(special, sized, ti, tf, buf, reps, Q, W, QD, DW, QDD, TM, TD, ME, gram, grad):
        for _ in range(reps):
            if special:
                _packed_law_rows(ti, tf, Q, W, QD, DW, buf, QDD, TM, TD, gram, grad, sized)
                _packed_measures(gram, ME)
            else:
                _packed_rows(ti, tf, Q, W, QD, DW, buf, QDD, TM, TD, ME, gram, grad)
        return ME[0]

    @njit(_nrt=False)
    def loop_tree(rows_kernel, ti, tf, buf, reps, Q, W, QD, DW, QDD, TM, TD, ME, gram, grad):
        for _ in range(reps):
            rows_kernel(ti, tf, Q, W, QD, DW, buf, QDD, TM, TD, ME, gram, grad)
        return ME[0]

    B, n = q.shape
    rows = (q.copy(), w.copy(), qd.copy(), dw.copy(), np.empty((B, n)), np.empty((B, n)), np.empty((B, 3)),
            np.empty(B), np.empty((B, 6)), np.empty(n))
    out = []
    spec = specialise.specialised(fr._ti, fr._tf, n)
    for special in (False, True, "tree"):
        if special == "tree":
            if spec is None:
                out.append(float("nan"))
                continue
            fn, args = loop_tree, (spec.packed_rows, fr._ti, fr._tf, np.zeros_like(fr._buf))
        else:
            fn, args = loop, (special, sized_for(fr._ti, n), fr._ti, fr._tf, np.zeros_like(fr._buf))
        fn(*args, 1, *rows)
        best = float("inf")
        for _ in range(5):
            c = time.thread_time()
            fn(*args, reps, *rows)
            best = min(best, time.thread_time() - c)
        out.append(1e6 * best / (reps * B))
    return tuple(out)


def states(tree, B, seed=0):
    rng = np.random.default_rng(seed)
    n = tree.n_motors
    q = rng.uniform(-1.0, 1.0, (B, n))
    omega = rng.normal(0.0, 2.0, (B, 3))
    q_dot = rng.normal(0.0, 5.0, (B, n))
    q_dot[:, 2:] += 300.0                            # flywheels spinning
    domega = rng.normal(0.0, 10.0, (B, 3))
    return q, omega, q_dot, domega


def machine():
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count()
    load = ", load average %.2f %.2f %.2f" % os.getloadavg() if hasattr(os, "getloadavg") else ""
    return (f"{platform.platform()}\n  CPU: {cpu}, {cpus} CPUs available{load}\n"
            f"  Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}")


def _peer(name, make):
    try:
        return make()
    except ImportError as e:
        print(f"  {name}: skipped ({e})")
    return None


# --------------------------------------------------------------------------------------------------


def row(label, med_min, note=""):
    med, best, cpu = med_min
    print(f"  {label:<52s} {med:10.3f} us   (min {best:.3f}, CPU {cpu:.3f}){'  ' + note if note else ''}")


def bench_device(label, tree, quick, targets=False):
    repeat = 7 if quick else 15
    q, w, qd, dw = states(tree, 1000)
    print(f"\n{label}: {len(tree.bodies)} bodies, {tree.n_motors} motors {tree.motors}")
    print("  per state, median of repeats:")
    results = {}
    results["numpy one"] = timed(lambda: rendering.render(tree, q[0], w[0], qd[0], dw[0], INERTIA_A),
                                 repeat=repeat)
    row("numpy reference, one state", results["numpy one"])
    results["numpy batch"] = timed(lambda: rendering.render(tree, q, w, qd, dw, INERTIA_A), 1000,
                                   repeat=max(3, repeat // 3), budget=1.0)
    row("numpy reference, batch of 1000", results["numpy batch"])

    t0 = time.perf_counter()
    fr = FastRenderer(tree, INERTIA_A).warmup()
    results["first call"] = time.perf_counter() - t0
    q0, w0, qd0, dw0 = q[0].copy(), w[0].copy(), qd[0].copy(), dw[0].copy()
    results["numba one"] = timed(lambda: fr.render_one(q0, w0, qd0, dw0), repeat=repeat)
    row("numba FastRenderer.render_one (from Python)", results["numba one"],
        f"target <= {TARGETS['one']:g}" if targets else "")
    ti, tf, buf = fr._ti, fr._tf, fr._buf
    results["numba one, shared kernel"] = timed(lambda: _render_one(ti, tf, q0, w0, qd0, dw0, buf), repeat=repeat)
    row("  kernels._render_one alone (the shared NRT entry)", results["numba one, shared kernel"],
        "(returns one array: render_one's path before, less its Python checks)")
    for B in (1, 100, 1000):
        args = (q[:B].copy(), w[:B].copy(), qd[:B].copy(), dw[:B].copy())
        results[f"numba batch {B}"] = timed(lambda: fr.render_batch(*args), B, repeat=repeat)
        row(f"numba FastRenderer.render_batch, B = {B}", results[f"numba batch {B}"],
            f"target <= {TARGETS['batch1000']:g}" if targets and B == 1000 else "")
    results["kernel loop"], results["kernel loop sized"], results["kernel loop tree"] = kernel_loop_ns(fr, q, w, qd, dw)
    row("  kernels._packed_rows alone, B = 1000, in a compiled loop", (results["kernel loop"],) * 3,
        "(CPU: the generic loop, for trees the generator does not handle)")
    row("  the same loop specialised by size (+ the measure)", (results["kernel loop sized"],) * 3,
        "(CPU: the integrator's _packed_law_rows; for kernels.SPECIALISED_SIZES only)")
    row("  the loop generated for this tree (+ the measure)", (results["kernel loop tree"],) * 3,
        "(CPU: render_batch's floor, compiled.specialise)")
    results["tree kernel"] = "generated" if fr.specialised is not None else "generic"
    qdd = np.zeros_like(q)
    results["numba id 1000"] = timed(lambda: fr.inverse_dynamics_batch(q, w, qd, dw, qdd), 1000, repeat=repeat)
    row("numba FastRenderer.inverse_dynamics_batch, B = 1000", results["numba id 1000"], "(eq. 5-6 only)")

    peers = {}
    peers["Pinocchio"] = _peer("Pinocchio", lambda: PinocchioLaw(tree, INERTIA_A))
    peers["MuJoCo"] = _peer("MuJoCo", lambda: MujocoLaw(tree, INERTIA_A))
    for name, law in peers.items():
        if law is not None:
            results[name] = timed(lambda: law(q0, w0, qd0, dw0), repeat=repeat)
            row(f"{name} lean, one state (q_ddot only)", results[name])
    if targets:
        print(f"  numba first call in this process (compile, or load from the on-disk cache): "
              f"{results['first call']:.2f} s")

    # correctness cross-check on 50 states
    K = 50
    ref = fr.render_batch(q[:K], w[:K], qd[:K], dw[:K])
    scale = np.max(np.abs(ref[0]), axis=1)
    for name, law in peers.items():
        if law is None:
            continue
        got = np.array([law(q[k], w[k], qd[k], dw[k]) for k in range(K)])
        err = np.max(np.max(np.abs(got - ref[0]), axis=1) / scale)
        note = ""
        if name == "MuJoCo" and np.any(tree.mass == 0):
            note = " (MuJoCo's minimum mass and inertia on the massless bodies)"
        print(f"  cross-check {name}: max |q_ddot - igen| / |q_ddot| over {K} states = {err:.2e}{note}")
        if name == "Pinocchio":
            res = 0.0
            for k in range(K):
                wrench = law.base_wrench(q[k], w[k], qd[k], dw[k], ref[0][k])
                res = max(res, np.max(np.abs(wrench - np.concatenate([np.zeros(3), ref[2][k]])))
                          / np.max(np.abs(ref[2][k])))
            print(f"  cross-check Pinocchio rnea: base wrench with igen's q_ddot = [0, tau_des] to {res:.2e}")
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args()

    print("bench_render: one evaluation of the rendering law (M, velocity terms, solve of eq. 8)")
    print("machine:", machine())
    for mod in ("pinocchio", "mujoco"):
        try:
            print(f"  {mod} {__import__(mod).__version__}")
        except ImportError:
            print(f"  {mod}: not installed")

    c = DoubleGimbalGyroscope()
    dgg = c.build(c.schema.validate(DGG_PARAMS, ()))
    proto = load_device(builtin_devices()["prototype"]).tree
    r = bench_device("DGG, paper section II-A parameters (massless gimbals)", dgg, args.quick, targets=True)
    p = bench_device("offset-mass prototype (devices/prototype.yaml)", proto, args.quick)

    print("\nsummary (median per state; CPU: this thread's CPU time, robust to the machine's load):")
    print(f"  DGG one state:  numpy {r['numpy one'][0]:.1f} us, numba {r['numba one'][0]:.2f} us "
          f"(x{r['numpy one'][0] / r['numba one'][0]:.0f}; CPU {r['numba one'][2]:.2f} us); target <= {TARGETS['one']:g} us: "
          f"{'met' if r['numba one'][2] <= TARGETS['one'] else 'MISSED'} (CPU)")
    print(f"  DGG B = 1000:   numpy {r['numpy batch'][0]:.2f} us, numba {r['numba batch 1000'][0]:.3f} us "
          f"(x{r['numpy batch'][0] / r['numba batch 1000'][0]:.0f}; CPU {r['numba batch 1000'][2]:.3f} us); "
          f"target <= {TARGETS['batch1000']:g} us: "
          f"{'met' if r['numba batch 1000'][2] <= TARGETS['batch1000'] else 'MISSED'} (CPU)")
    for name in ("Pinocchio", "MuJoCo"):
        if name in r:
            print(f"  DGG one state through {name}: {r[name][0]:.1f} us "
                  f"({r[name][0] / r['numba one'][0]:.1f}x igen's render_one; CPU {r[name][2]:.1f} us, "
                  f"{r[name][2] / r['numba one'][2]:.1f}x)")
    print(f"  DGG B = 1000, the row kernel alone in a compiled loop (CPU): {r['kernel loop tree']:.3f} us a state "
          f"(render_batch's, generated for the tree), {r['kernel loop']:.3f} us (the generic loop), "
          f"{r['kernel loop sized']:.3f} us (specialised by size, the integrator's)")
    print(f"  prototype:      numba one {p['numba one'][0]:.2f} us, B = 1000 {p['numba batch 1000'][0]:.3f} us "
          f"(CPU {p['numba one'][2]:.2f}, {p['numba batch 1000'][2]:.3f} us)")
    print("  " + machine().splitlines()[1].strip())


if __name__ == "__main__":
    main()
