"""The fixed-rate bench loop: read -> update -> write, with the hardware lifecycle and fault handling.

Pacing is deadline based: tick ``k`` is due at ``t0 + k T``. The loop waits for the deadline and
never bursts to catch up: if a tick ends after the next deadline (an overrun), the deadlines it
missed are *skipped* (counted as overruns; the next tick runs at the next future deadline), and more
than ``max_overruns_in_a_row`` overrunning ticks in a row is an :class:`OverrunStorm`.

Clocks: :class:`VirtualClock` (the default for the simulated bench) jumps to each deadline, so the
run goes as fast as the computer allows and is deterministic; :class:`RealClock` (``--realtime``, and
always with hardware) waits on ``time.perf_counter`` in two stages: ``time.sleep`` until a spin
margin (at least ``SPIN_S`` = 150 us) before the deadline, then a busy-wait to the deadline itself.
Why: ``time.sleep`` alone wakes 50-100 us late on a quiet Linux machine (timer slack, scheduler) and
up to ~1 ms late in a loaded VM, and that would be the jitter; spinning the whole period would burn
a core. The sleep is repeated if it wakes early; the margin adapts to the lateness observed (see
:class:`RealClock`) but never beyond ``MAX_SPIN_FRACTION`` (30 %) of the period; the spin is a bare
loop on the clock (``time.sleep(0)`` is a system call that itself can take 50 us). Never a burst: a
late tick skips deadlines (above). The real clock also asks for ``SCHED_FIFO`` scheduling
(:meth:`RealClock.enter_realtime`), so ordinary processes cannot preempt the loop; the summary's
``scheduler`` says whether it was granted. The real clock's zero is the loop's start
(:meth:`RealClock.restart`), not the moment the bench was built.

Why the spin is bounded (issue 14, measured): the margin used to adapt up to 2 ms, more than the
1 ms period, after one late wake-up; the loop then spun the whole period (11 208 of 21 000 ticks
never slept; 16.2 s of CPU in 21.7 s) and, as a ``SCHED_FIFO`` thread, ran into the kernel's
real-time throttling (``sched_rt_runtime_us`` = 950 ms per 1 s: ``dmesg`` "sched: RT throttling
activated"), which stops every real-time thread of the CPU for the rest of the second: the
40-50 ms stalls (compute max 50 ms, jitter max 52 ms, 540 overruns in 21 s). They came at the log's
chunk hand-overs (``benchmarks/trace_loop.py``: 5 of the 8 ticks over 1 ms, 38-52 ms each, began
0.1-0.3 ms before the writer's ``fsync``, at ticks 2201, 5500, 6500, 8402, 10300): the writer,
waiting for the GIL that a spinning loop never released, forced a switch after CPython's 5 ms
interval, and the loop, waiting for the GIL back on a CPU whose real-time budget its spinning had
spent, waited out the throttle. No garbage collection ran in the loop. A late wake-up of
several ms (the VM's vCPU descheduled: the bare paced loop of ``benchmarks/bench_loop.py`` sees them
too) is not absorbed by any margin shorter than the period, so the margin is capped instead:
the loop's CPU stays near 30 % and the throttling never triggers.

During the loop Python's cyclic garbage collector is off (``gc.disable``; a full collection of a
process with numba and scipy loaded takes 170 ms, measured): the per-tick objects have no reference
cycles (a test checks that a run leaves nothing for the collector) and are freed by reference
counting; one full collection runs before the loop, and the collector is restored when it ends. The backends
and the controller load their compiled kernels when they are built, not in the first ticks. On the
real clock the interpreter's thread switch interval is lowered to ``SWITCH_INTERVAL_S`` (100 us)
for the loop: a thread holding the GIL when the loop wakes (the log writer, a live panel's refresh)
is made to hand it over within that time instead of CPython's default 5 ms, i.e. within the spin
margin, not past the deadline.

Timing statistics (every tick, in the log and the summary): ``jitter`` = tick start minus its
deadline, ``compute`` = wall time from tick start to the end of ``write`` (always measured on the
wall clock, also in virtual time), ``overruns`` = deadlines skipped.

Faults: any :class:`BenchFault` raised by a backend, by the sensor watchdog (IMU/F-T staleness,
sequence gaps, drive faults) or by the controller (limits), and Ctrl-C (``KeyboardInterrupt`` ->
:class:`UserAbort`), end the loop at once: the motors are deactivated first (safe state: zero
torque), within the same tick, i.e. within one period of the detection; then the sensors; then every
backend is cleaned up and the log is flushed. The result names the fault; ``igen run`` exits with its
code.

A second Ctrl-C during that shutdown must not cut it short (it used to leave no ``summary.json``):
:class:`CtrlCGuard` replaces Python's SIGINT handler for the run. The first Ctrl-C raises
``KeyboardInterrupt`` as usual (-> :class:`UserAbort`) and switches the guard to *shielded*; from
then on, and from the moment the loop ends for any reason until the guard is left, a Ctrl-C is
logged ("securing the safe state and the log first") and counted, never raised. ``igen run`` holds
the guard around the whole session, so the summary is written too, and exits 130.

Nothing here is silent: a backend whose ``deactivate`` or ``cleanup`` fails is logged (logger
``igen.bench``, which ``igen run`` sends to ``run.log`` in the run's directory and, at warning level,
to the terminal) and the others still run.
"""

from __future__ import annotations

import gc
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .interfaces import (BenchFault, DriveFault, FtTimeout, ImuSequenceGap, ImuTimeout, OverrunStorm,
                         UserAbort)

SPIN_S = 150e-6
"""Busy-wait at least this long before each deadline (after sleeping until then): above
``time.sleep``'s usual overshoot on a quiet Linux machine, short enough to leave the core idle most
of the period. :class:`RealClock` raises it on a machine whose sleeps wake later."""
MAX_SPIN_S = 2e-3
MAX_SPIN_FRACTION = 0.3
"""The spin margin never exceeds this fraction of the period (see the module docstring: a longer
spin drove the loop into the kernel's real-time throttling, 40-50 ms stalls)."""
SWITCH_INTERVAL_S = 100e-6
"""``sys.setswitchinterval`` during a real-time loop (CPython's default is 5 ms)."""
REALTIME_PRIORITY = 50
"""SCHED_FIFO priority the real clock asks for (1-99; the paper's bench ran on QNX, a real-time OS)."""
TIMING_COLUMNS = [("jitter_us", "us"), ("compute_us", "us"), ("overruns", "1")]

logger = logging.getLogger("igen.bench")


class CtrlCGuard:
    """SIGINT handling for a bench run (see the module docstring). Re-entrant: an inner ``with``
    (``run_loop``'s own) reuses the outer guard. Outside the main thread (where Python cannot set
    signal handlers) it does nothing and Ctrl-C keeps its default behaviour."""

    _active = None

    def __init__(self):
        self.shielded = False
        self.presses = 0
        self._old = None
        self._owner = False

    def __enter__(self):
        outer = CtrlCGuard._active
        if outer is not None:
            return outer
        if threading.current_thread() is not threading.main_thread():
            return self
        self._old = signal.signal(signal.SIGINT, self._handler)
        self._owner = True
        CtrlCGuard._active = self
        return self

    def __exit__(self, *exc):
        if self._owner:
            signal.signal(signal.SIGINT, self._old if self._old is not None else signal.default_int_handler)
            CtrlCGuard._active = None
            self._owner = False
        return False

    def _handler(self, signum, frame):
        self.presses += 1
        if not self.shielded:
            self.shielded = True          # the shutdown this Ctrl-C starts must not be cut by the next
            raise KeyboardInterrupt
        logger.warning("Ctrl-C again: securing the safe state and the log first (the run is stopping)")


def active_guard():
    """The guard of the run in progress, or a fresh unshielded one (``run_loop`` outside ``igen run``)."""
    return CtrlCGuard._active or CtrlCGuard()


class VirtualClock:
    """Bench time that jumps to each deadline (faster than real time, deterministic)."""

    realtime = False

    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t

    def sleep_until(self, t):
        if t > self.t:
            self.t = t

    def advance(self, dt):
        self.t += dt


class RealClock:
    """Wall-clock bench time from ``time.perf_counter`` (zero at construction).

    :meth:`sleep_until` sleeps until ``spin_s`` before the deadline, then busy-waits to it. The spin
    margin adapts to the machine: a sleep that wakes later than half the margin raises it to twice
    that lateness, and it decays back toward ``SPIN_S`` by 1 us a call, so a machine whose timer
    wakes 100 us late spins ~200 us instead of missing its deadlines, and a quiet one spins
    ~150 us. It never exceeds ``spin_max``: ``MAX_SPIN_FRACTION`` of ``period_s`` (at most
    ``MAX_SPIN_S``), so the loop sleeps every period (see the module docstring: spinning a whole
    period ran into the kernel's real-time throttling)."""

    realtime = True

    def __init__(self, spin_s=SPIN_S, period_s=None):
        self.t0 = time.perf_counter()
        self.spin_min = float(spin_s)
        self.spin_s = float(spin_s)
        self.spin_max = MAX_SPIN_S
        if period_s is not None:
            self.cap_spin(period_s)

    def restart(self):
        """Bench time zero = now (``run_loop`` calls this as the loop starts: the seconds spent
        building the bench, 0.2-0.6 s, are not bench time; on the simulated bench the plant would
        integrate them in the first tick, and an injected fault could fire before it)."""
        self.t0 = time.perf_counter()

    def cap_spin(self, period_s):
        """Bound the spin margin to ``MAX_SPIN_FRACTION`` of ``period_s`` (``run_loop`` calls this
        with its period)."""
        self.spin_max = max(self.spin_min, min(MAX_SPIN_S, MAX_SPIN_FRACTION * float(period_s)))
        self.spin_s = min(self.spin_s, self.spin_max)

    def now(self):
        return time.perf_counter() - self.t0

    @staticmethod
    def enter_realtime(priority=REALTIME_PRIORITY):
        """Ask the kernel for ``SCHED_FIFO`` (needs root or CAP_SYS_NICE): a real-time thread is not
        preempted by ordinary processes, which cause most of the jitter on a shared machine; the
        kernel's RT throttling still leaves them 5 % of the CPU. Returns ``(description, restore)``;
        when refused the loop runs as an ordinary process and the description says why."""
        # Every thread of the process, not only this one: the log writer takes the GIL to hand a
        # chunk to the OS, and preempted while it holds it (an ordinary thread on a busy core) it
        # would stall the loop for a scheduler quantum (the priority inversion seen as 2-30 ms
        # overruns every 0.1 s, at each chunk).
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:
            tids = [0]
        before = []
        try:
            for tid in tids:
                before.append((tid, os.sched_getscheduler(tid), os.sched_getparam(tid)))
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except (AttributeError, OSError) as exc:
            _restore(before)
            return f"SCHED_OTHER (SCHED_FIFO refused: {exc})", lambda: None
        return f"SCHED_FIFO priority {priority} ({len(tids)} threads)", lambda: _restore(before)

    def sleep_until(self, t):
        """Sleep until ``spin_s`` before ``t``, then spin to ``t`` (see the module docstring)."""
        deadline = self.t0 + t
        clock = time.perf_counter
        margin = self.spin_s
        wake = deadline - margin
        left = wake - clock()
        if left > 0:
            while left > 0:                 # coarse: the kernel's timer (may wake late, or early)
                time.sleep(left)
                left = wake - clock()
            late = -left
            if late > 0.5 * margin:
                margin = 2.0 * late
        self.spin_s = min(self.spin_max, max(self.spin_min, margin - 1e-6))
        while clock() < deadline:           # fine: busy-wait (no system call: sleep(0) can take 50 us)
            pass


def _restore(saved):
    for tid, policy, param in saved:
        try:
            os.sched_setscheduler(tid, policy, param)
        except OSError:   # the thread has ended
            pass


@dataclass
class Watchdog:
    """Sensor health checks shared by every backend: staleness, sequence gaps, drive faults."""

    imu_timeout_s: float
    max_gap: int
    ft_timeout_s: float | None
    sample_rate_hz: float = 1000.0
    last_imu_t: float = 0.0
    last_seq: int | None = None
    last_sample_t: float = 0.0
    last_ft_t: float = 0.0

    def start(self, t):
        self.last_imu_t = self.last_ft_t = t

    def imu(self, t, sample):
        if sample is None:
            if t - self.last_imu_t > self.imu_timeout_s:
                raise ImuTimeout(f"IMU: no new sample for {(t - self.last_imu_t) * 1e3:.1f} ms "
                                 f"(limit {self.imu_timeout_s * 1e3:.0f} ms) at t = {t:.3f} s")
            return
        if self.last_seq is not None:
            # samples lost on the way = the jump in seq beyond what the elapsed time explains (a read
            # after a late tick legitimately drains several frames and returns the newest)
            # (measured on the samples' own time stamps, which a preempted loop does not distort)
            expected = max(1, int(round((sample.t - self.last_sample_t) * self.sample_rate_hz)))
            gap = sample.seq - self.last_seq - expected
            if gap > self.max_gap or sample.seq <= self.last_seq:
                raise ImuSequenceGap(f"IMU: sequence jumped from {self.last_seq} to {sample.seq} "
                                     f"({gap} samples lost, limit {self.max_gap}) at t = {t:.3f} s")
        self.last_seq = sample.seq
        self.last_sample_t = sample.t
        self.last_imu_t = t

    def motors(self, t, state):
        if state.faults:
            raise DriveFault(f"drive fault at t = {t:.3f} s: {'; '.join(state.faults)}")

    def ft(self, t, sample):
        if self.ft_timeout_s is None:
            return
        if sample is None:
            if t - self.last_ft_t > self.ft_timeout_s:
                raise FtTimeout(f"F/T: no new sample for {(t - self.last_ft_t) * 1e3:.1f} ms "
                                f"(limit {self.ft_timeout_s * 1e3:.0f} ms) at t = {t:.3f} s")
            return
        self.last_ft_t = t


@dataclass
class LoopResult:
    """What a loop run did: ticks, timing statistics and how it ended."""

    ticks: int
    period_s: float
    status: str = "ok"                  # ok | a fault kind
    message: str = ""
    code: int = 0
    fault_t: float | None = None        # bench time the fault was detected
    safe_state_s: float | None = None   # wall time from detection to motors deactivated
    timing: dict = field(default_factory=dict)
    scheduler: str = "virtual clock"
    wall_s: float = 0.0
    bench_s: float = 0.0

    @property
    def success(self):
        return self.status == "ok"


def timing_stats(jitter_s, compute_s, overruns, period_s):
    def pct(x, p):
        return float(np.percentile(x, p)) * 1e6 if x.size else 0.0
    j = np.abs(np.asarray(jitter_s))
    c = np.asarray(compute_s)
    return {"period_us": period_s * 1e6, "jitter_p50_us": pct(j, 50), "jitter_p99_us": pct(j, 99),
            "jitter_max_us": float(j.max(initial=0.0)) * 1e6, "compute_p50_us": pct(c, 50),
            "compute_p99_us": pct(c, 99), "compute_max_us": float(c.max(initial=0.0)) * 1e6,
            "overruns": int(overruns)}


def run_loop(imu, motors, ft, controller, clock, period_s, ticks, log=None, *, watchdog=None,
             max_overruns_in_a_row=10, on_tick=None, fast=None) -> LoopResult:
    """Run ``ticks`` periods of read -> update -> write with the lifecycle around them.

    ``controller`` has ``start(motor_state)`` and ``update(t, imu_sample, motor_state, ft_sample) ->
    (MotorCommand, row)``; ``log`` (a :class:`~igen_cli.bench.log.BenchLog`) receives ``row`` plus
    the timing columns every tick; ``on_tick(k, t, row, timing)`` is called (e.g. by a live display)
    every tick. Never raises a :class:`BenchFault`: the result carries it.

    ``fast`` (a :class:`~igen_cli.bench.fastloop.FastBench`, virtual clock and simulated backends
    only) runs as many ticks as it can in compiled code at the top of each tick (the same tick
    sequence, see that module); the lifecycle, faults and timing stay here.
    """
    with CtrlCGuard() as guard:
        guard.shielded = False            # a new loop (an experiment's next run): Ctrl-C stops it
        try:
            return _run_loop(imu, motors, ft, controller, clock, period_s, ticks, log, watchdog,
                             max_overruns_in_a_row, on_tick, guard, fast)
        finally:
            guard.shielded = True         # the loop is over: the caller secures the log and summary


def _run_loop(imu, motors, ft, controller, clock, period_s, ticks, log, watchdog, max_overruns_in_a_row,
              on_tick, guard, fast):
    bench_log = log
    backends = [b for b in (motors, imu, ft) if b is not None]
    res = LoopResult(ticks=0, period_s=period_s)
    jit = np.empty(ticks)
    comp = np.empty(ticks)
    overruns = 0
    late_in_a_row = 0
    gc_enabled = gc.isenabled()
    gc.collect()                            # start clean, then no collector pauses in the loop
    gc.disable()
    restore_scheduler = lambda: None       # noqa: E731
    switch_interval = sys.getswitchinterval()
    if clock.realtime:
        if hasattr(clock, "cap_spin"):
            clock.cap_spin(period_s)
        res.scheduler, restore_scheduler = clock.enter_realtime()
        sys.setswitchinterval(min(switch_interval, SWITCH_INTERVAL_S))
        if hasattr(clock, "restart"):
            clock.restart()
    wall0 = time.perf_counter()
    configured = []
    t = 0.0
    try:
        try:
            for b in backends:
                b.configure()
                configured.append(b)
            for b in backends:
                b.activate()
            start = clock.now()
            controller.start(motors.read())
            if watchdog is not None:
                watchdog.start(start)
            deadline = start
            k = 0
            while k < ticks:
                if fast is not None:        # compiled ticks (virtual clock): a block at a time
                    done, deadline, t_fast, fault = fast.advance(k, ticks, deadline, start, period_s, clock, log,
                                                                 jit, comp, overruns, on_tick)
                    k += done
                    res.ticks = k
                    if t_fast is not None:
                        t = t_fast
                    if fault is not None:
                        raise fault
                    if done:
                        continue
                now = clock.now()
                if now > deadline:          # the last tick ran past this deadline: skip, never burst
                    skipped = int((now - deadline) // period_s) + 1
                    overruns += skipped
                    deadline += skipped * period_s
                    late_in_a_row += 1
                    if late_in_a_row > max_overruns_in_a_row:
                        raise OverrunStorm(f"{late_in_a_row} ticks in a row overran their period "
                                           f"({overruns} periods skipped in all) at t = {now - start:.3f} s")
                else:
                    late_in_a_row = 0
                clock.sleep_until(deadline)
                w0 = time.perf_counter()
                t = deadline - start
                jitter = clock.now() - deadline
                s_imu = imu.read()
                if watchdog is not None:
                    watchdog.imu(clock.now(), s_imu)
                s_mot = motors.read()
                if watchdog is not None:
                    watchdog.motors(clock.now(), s_mot)
                s_ft = ft.read() if ft is not None else None
                if watchdog is not None:
                    watchdog.ft(clock.now(), s_ft)
                cmd, row = controller.update(t, s_imu, s_mot, s_ft)
                motors.write(cmd)
                c = time.perf_counter() - w0
                jit[k], comp[k] = jitter, c
                timing = (jitter * 1e6, c * 1e6, overruns)
                if bench_log is not None:
                    bench_log.append(row, timing)
                if on_tick is not None:
                    on_tick(k, t, row, timing)
                k += 1
                res.ticks = k
                deadline += period_s
        except KeyboardInterrupt:
            raise UserAbort(f"stopped by the user (Ctrl-C) at t = {t:.3f} s") from None
    except BenchFault as fault:
        guard.shielded = True
        d0 = time.perf_counter()
        _deactivate_all(motors, backends)
        res.safe_state_s = time.perf_counter() - d0
        res.status, res.message, res.code = fault.kind, str(fault), fault.code
        res.fault_t = t
        logger.info("fault (%s) at t = %.3f s: %s; motors deactivated in %.3g ms", fault.kind, t, fault,
                    res.safe_state_s * 1e3)
    except BaseException:
        guard.shielded = True
        logger.exception("unexpected error in the bench loop at t = %.3f s: safe state, then re-raise", t)
        _deactivate_all(motors, backends)   # a bug or an unexpected error: safe state, then re-raise
        raise
    else:
        guard.shielded = True
        _deactivate_all(motors, backends)
    finally:
        guard.shielded = True
        restore_scheduler()
        sys.setswitchinterval(switch_interval)
        if gc_enabled:
            gc.enable()
        for b in configured:
            try:
                b.cleanup()
            except Exception:  # noqa: BLE001 - cleanup must not hide the fault that brought us here
                logger.warning("cleanup of %s failed", type(b).__name__, exc_info=True)
        if bench_log is not None:
            bench_log.close()
        n = res.ticks
        res.timing = timing_stats(jit[:n], comp[:n], overruns, period_s)
        res.wall_s = time.perf_counter() - wall0
        res.bench_s = n * period_s
    return res


def _deactivate_all(motors, backends):
    """Motors first (safe state), then the sensors; every deactivate runs even if one fails."""
    for b in [motors] + [b for b in backends if b is not motors]:
        try:
            b.deactivate()
        except Exception:  # noqa: BLE001 - every backend still gets its deactivate
            logger.error("deactivate of %s failed (the others are still deactivated)", type(b).__name__,
                      exc_info=True)
        except KeyboardInterrupt:  # outside igen run's guard: a second Ctrl-C must not skip the others
            logger.warning("Ctrl-C during the safe state of %s: ignored until every backend is deactivated",
                        type(b).__name__)
