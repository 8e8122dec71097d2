"""The real-time bench loop's defences against stalls (issue 14), checked without timing anything:

* the spin margin stays a fraction of the period, so the loop sleeps every period (spinning whole
  periods ran a SCHED_FIFO loop into the kernel's RT throttling: 40-50 ms stalls);
* no garbage collection inside the loop, and the ticks leave nothing for the collector;
* the log's chunk buffers come from a pool (nothing allocated per chunk) and every sample appended
  before a fault is in the file, mid-chunk too;
* the live panel has no refresh thread (it held the GIL 5 ms a refresh) and refreshes from the
  loop's callback at its low rate.
"""

import gc
import io
import queue
import threading
import time
import tracemalloc

import numpy as np
import pytest

from _devices import short_config
from _loops import NullBench
from igen_cli.bench import loop as loop_mod
from igen_cli.bench.log import BenchLog, read_log, read_log_dict
from igen_cli.bench.loop import MAX_SPIN_FRACTION, SPIN_S, RealClock, VirtualClock, run_loop
from igen_cli.bench.session import run_session
from igen_cli.device import load_device
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario

GENTLE = Scenario().with_(motion=AxisSine(axis=(0, 1, 0), amplitude_rad=np.radians(20), frequency_hz=0.5),
                          inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=0.3)


@pytest.fixture(scope="module")
def proto():
    return load_device("prototype")




def _late_sleeps(monkeypatch, every, late_s):
    """``time.sleep`` that wakes ``late_s`` late once every ``every`` calls (a stalled vCPU); returns
    the call counter."""
    real = time.sleep
    calls = [0]

    def sleep(s):
        calls[0] += 1
        real(s + (late_s if calls[0] % every == 0 else 0.0))
    monkeypatch.setattr(time, "sleep", sleep)
    return calls


def test_a_late_wake_up_cannot_raise_the_spin_past_a_fraction_of_the_period(monkeypatch):
    clock = RealClock(period_s=1e-3)
    _late_sleeps(monkeypatch, every=1, late_s=3e-3)      # every sleep wakes 3 ms late
    clock.sleep_until(clock.now() + 1e-3)
    assert SPIN_S <= clock.spin_s <= MAX_SPIN_FRACTION * 1e-3 + 1e-12


def test_run_loop_sleeps_every_period_after_a_stall(monkeypatch):
    """One sleep in 40 wakes 3 ms late: the loop still sleeps (nearly) every period. Before the cap,
    one such wake-up set a 2 ms margin and the loop spun every period for the next second."""
    nothing = NullBench()
    clock = RealClock()                                   # no period given: run_loop caps it
    calls = _late_sleeps(monkeypatch, every=40, late_s=3e-3)
    ticks = 300
    res = run_loop(nothing, nothing, None, nothing, clock, 1e-3, ticks, max_overruns_in_a_row=1000)
    assert res.status == "ok" and res.ticks == ticks
    assert clock.spin_max <= MAX_SPIN_FRACTION * 1e-3 + 1e-12
    assert calls[0] >= 0.5 * ticks      # before the cap: ~0 (it spun); the margin keeps load out of the figure


def test_no_garbage_collection_inside_the_loop_and_nothing_left_for_it(tmp_path, proto):
    """The Python loop (the real-time path's tick, here on the virtual clock) runs with the
    collector off, and its ticks make no reference cycles: a collection at the last tick finds no
    garbage made after the first ticks."""
    events, found = [], {}

    def on_gc(phase, info):
        events.append((phase, in_loop[0]))
    in_loop = [False]

    def on_tick(k, t, row, timing):
        in_loop[0] = True
        if k == 20:
            found["warm"] = gc.collect()
        if k == ticks - 1:
            found["end"] = gc.collect()
            in_loop[0] = False
    cfg = short_config(proto)
    ticks = int(round((cfg["calibration_s"] + cfg["spinup_s"] + GENTLE.duration_s) * cfg["loop_rate_hz"]))
    thresholds = gc.get_threshold()
    gc.set_threshold(1)                                   # an enabled collector would run every few objects
    gc.callbacks.append(on_gc)
    try:
        r = run_session(proto, GENTLE, tmp_path, config=cfg, loop="python", on_tick=on_tick, csv=False)
    finally:
        gc.callbacks.remove(on_gc)
        gc.set_threshold(*thresholds)
    assert r.loop.status == "ok" and r.loop.ticks == ticks
    # the only collections while ticking are this test's own two
    assert sum(1 for phase, inside in events if phase == "start" and inside) == 2
    assert found["end"] == 0, f"the ticks left {found['end']} objects in reference cycles"
    assert gc.isenabled()                                 # restored after the loop


def test_log_chunk_buffers_come_from_the_pool(tmp_path):
    log = BenchLog(tmp_path, ["a", "b"], chunk_samples=10, spare_chunks=3)
    seen = set()
    for k in range(400):
        log.append([k, -k])
        seen.add(id(log._buf))
        if k % 10 == 9:                                   # let the writer keep up: every buffer back
            for _ in range(1000):
                if log._free.qsize() >= 3:
                    break
                time.sleep(0.01)
    log.close()
    assert log.allocated_chunks == 0
    assert len(seen) <= 4                                 # the same few buffers, over and over
    d = read_log(tmp_path)[1]
    np.testing.assert_array_equal(d[:, 0], np.arange(400))
    np.testing.assert_array_equal(d[:, 1], -np.arange(400))


def _written(log, spare=8):
    """Wait until the writer has handed every buffer back (no timing assumed)."""
    for _ in range(1000):
        if log._free.qsize() >= spare:
            return
        time.sleep(0.01)


def test_log_append_allocates_nothing(tmp_path):
    log = BenchLog(tmp_path, [f"c{i}" for i in range(90)], chunk_samples=100)
    row, tail = np.arange(87.0), (1.0, 2.0, 3)
    for _ in range(250):                                  # warm: every pooled buffer handed over once
        log.append(row, tail)
    _written(log)
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for _ in range(300):                              # three chunks handed to the writer
            log.append(row, tail)
        _written(log)                                     # ... and written
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    log.close()
    assert peak < 100 * 90 * 8 / 2, f"{peak} bytes at the peak while appending 3 chunks (a chunk is 72 kB)"
    assert read_log(tmp_path)[1].shape[0] == 550


def test_a_slow_disk_gets_new_buffers_never_loses_samples(tmp_path, monkeypatch):
    log = BenchLog(tmp_path, ["a"], chunk_samples=5, spare_chunks=0)
    gate = threading.Event()

    class SlowPool(queue.SimpleQueue):
        def put(self, buf):                               # the writer hands buffers back late
            gate.wait(5)
            super().put(buf)
    log._free = SlowPool()
    for k in range(23):
        log.append([k])
    gate.set()
    log.close()
    assert log.allocated_chunks >= 1
    np.testing.assert_array_equal(read_log(tmp_path)[1][:, 0], np.arange(23))


@pytest.mark.parametrize("realtime", [False, True])
def test_python_loop_fault_mid_chunk_keeps_every_sample(tmp_path, proto, realtime):
    """A fault between two chunk ends (chunks of 100 rows at 1 kHz): every tick's row up to the
    fault is in the log, on the virtual and on the real clock."""
    cfg = short_config(proto)
    t_fault = 0.2537
    r = run_session(proto, GENTLE, tmp_path, config=cfg, loop="python", realtime=realtime,
                    faults={"drive-fault": t_fault}, csv=False)
    assert r.loop.status == "drive-fault"
    d = read_log_dict(tmp_path / "log")
    assert d["t"].size == r.loop.ticks
    # bench time from the loop's start: the fault fires at the first tick at or after its time, and
    # the log ends with the tick before it (a stall on the real clock may skip ticks, never samples)
    assert r.loop.fault_t >= t_fault - 1e-9 and d["t"][-1] < r.loop.fault_t
    if not realtime:
        assert r.loop.ticks % 100 not in (0, 1)           # the fault is mid-chunk
        assert r.loop.fault_t == pytest.approx(t_fault, abs=1e-3)
        np.testing.assert_allclose(d["t"], np.arange(r.loop.ticks) * 1e-3, atol=1e-9)
    else:
        assert d["t"][0] < 0.05                           # the clock started with the loop, not with the bench


def test_live_panel_has_no_refresh_thread_and_refreshes_at_its_rate(monkeypatch, proto):
    import igen_cli.commands.run as run_cmd
    from rich.console import Console
    out = io.StringIO()
    monkeypatch.setattr(run_cmd, "console", Console(file=out, force_terminal=True, width=100))
    threads = threading.active_count()
    n = proto.tree.n_motors
    row = np.zeros(3 + 9 + 8 * n + 13)
    with run_cmd._Live(True, proto) as panel:
        assert threading.active_count() == threads        # no auto-refresh thread holding the GIL
        refreshes = []
        monkeypatch.setattr(panel.live, "refresh", lambda: refreshes.append(1))
        for k in range(1000):                             # 1 s of ticks at 1 kHz
            panel.on_tick(k, k * 1e-3, row, (1.0, 50.0, 0))
    assert len(refreshes) == pytest.approx(1.0 / run_cmd._Live.REFRESH_S, abs=1)


def test_virtual_clock_never_sleeps():
    c = VirtualClock()
    c.sleep_until(5.0)
    assert c.now() == 5.0 and not c.realtime and loop_mod.RealClock.realtime
