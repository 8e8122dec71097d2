"""A bench log that survives a crash: every loop sample, written in flushed and fsynced chunks.

Layout of a log directory:

* ``columns.json`` - written first: ``{"columns": [...], "units": {...}, "chunk_samples": N}``.
* ``samples.f64``  - the samples as raw little-endian float64 rows, appended one chunk (``N`` rows)
  at a time, each chunk followed by ``flush`` and ``os.fsync``.

Why raw rows: appending bytes is the one write that leaves a valid prefix whatever the moment the
process dies (a CSV line or an ``.npz`` can be cut in the middle of its structure); the reader keeps
the whole rows and drops a torn tail. Why a writer thread: ``fsync`` can block for milliseconds
(measured on a shared VM: median 0.9 ms, p99 85 ms, max 463 ms), which a 1 kHz loop cannot wait
for; the loop only hands a finished chunk buffer to a queue, the thread does the I/O, the chunks
waiting in the queue at one fsync. Nothing is allocated or copied per chunk: the chunk buffers
come from a small pool (``spare_chunks``), the writer hands each one back once its bytes are in the
file, and it writes the buffer's memory as it is (no ``tobytes`` copy), so the thread holds the GIL
for microseconds (the write and the fsync release it). A disk slower than the loop for longer than
the pool lasts gets a new buffer rather than a lost sample. :meth:`BenchLog.close` (called on
every exit path, fault or not) writes the partial last chunk and waits for the thread: every
sample appended before a fault is in the file.

At a crash (the process killed), what was fsynced is there: every sample up to the last complete
chunk, i.e. at most ``N`` samples (``N / loop rate`` seconds; 0.1 s by default) are lost.
:func:`read_log` reads what is there.
"""

from __future__ import annotations

import json
import os
import queue
import threading
from pathlib import Path

import numpy as np

from ..errors import IgenError

SAMPLES = "samples.f64"
COLUMNS = "columns.json"


_LITTLE_F8 = np.dtype("<f8") == np.dtype(float)


class BenchLog:
    """Append-only sample log; ``append(row)`` is cheap (a copy into a preallocated chunk).

    ``spare_chunks``: chunk buffers allocated up front besides the one being filled (each of
    ``chunk_samples`` rows): the chunks the writer may lag behind without a buffer being allocated
    in the loop. ``allocated_chunks`` counts the buffers made after the start (0 unless the disk fell
    that far behind)."""

    def __init__(self, out_dir, columns, units=None, chunk_samples=100, meta=None, spare_chunks=8):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self.width = len(self.columns)
        self.chunk = int(chunk_samples)
        (self.dir / COLUMNS).write_text(json.dumps({"columns": self.columns, "units": units or {},
                                                    "chunk_samples": self.chunk, **(meta or {})}, indent=1))
        self._fh = open(self.dir / SAMPLES, "wb")
        self._free = queue.SimpleQueue()        # chunk buffers the writer has handed back
        for _ in range(max(0, int(spare_chunks))):
            self._free.put(self._new_chunk())
        self.allocated_chunks = 0
        self._batch_chunks = max(1, int(spare_chunks) // 2)
        self._buf = self._new_chunk()
        self._k = 0
        self.samples = 0
        self._q = queue.SimpleQueue()           # lists of (buffer, rows) to write; None = stop
        self._error = None
        self._thread = threading.Thread(target=self._writer, name="igen-bench-log", daemon=True)
        self._thread.start()

    def _new_chunk(self):
        return np.empty((self.chunk, self.width))

    def _writer(self):
        """Write and fsync the chunks handed over, every chunk waiting in the queue at one fsync:
        the compiled virtual-clock loop hands over chunks far faster than a disk fsyncs (60 x real
        time: 600 a second; one fsync each made the run wait ~1.6 ms a chunk at close), while a
        real-time loop's chunks (10 a second) still get one fsync each. A queue item is a list of
        chunks: :meth:`extend` hands a compiled block's chunks over as one (one fsync a block at
        most; handed one by one, the writer woke at the first and fsynced about twice a block).
        Each buffer goes back to the pool once written."""
        while True:
            items = [self._q.get()]
            while items[-1] is not None:
                try:
                    items.append(self._q.get_nowait())
                except queue.Empty:
                    break
            stop = items[-1] is None
            if stop:
                items.pop()
            blocks = [chunk for item in items for chunk in item]
            if blocks:
                try:
                    for buf, rows in blocks:
                        block = buf[:rows]
                        self._fh.write(memoryview(block).cast("B") if _LITTLE_F8 else
                                       block.astype("<f8").tobytes())
                        self._free.put(buf)
                    self._fh.flush()
                    os.fsync(self._fh.fileno())
                except OSError as exc:  # keep the loop running; close() reports it
                    self._error = exc
            if stop:
                return

    def _hand_over(self, rows, batch=None):
        """Queue the current chunk buffer (its first ``rows`` rows) and take a free one; with a list
        ``batch``, append it there instead (the caller queues the list)."""
        if batch is None:
            self._q.put([(self._buf, rows)])
        else:
            batch.append((self._buf, rows))
        try:
            self._buf = self._free.get_nowait()
        except queue.Empty:                     # the disk is behind by the whole pool
            self._buf = self._new_chunk()
            self.allocated_chunks += 1
        self._k = 0

    def append(self, row, tail=None):
        """Append one sample: ``row``, followed by ``tail`` when given (the loop's timing columns;
        two slice copies are cheaper than concatenating them first)."""
        if tail is None:
            self._buf[self._k] = row
        else:
            w = len(row)
            self._buf[self._k, :w] = row
            self._buf[self._k, w:] = tail
        self._k += 1
        self.samples += 1
        if self._k == self.chunk:
            self._hand_over(self.chunk)

    def extend(self, rows):
        """Append a block of samples ``rows (m, width)`` (the compiled loop's log block): slice
        copies into the chunk buffer, the full chunks handed to the writer a few together (one
        queue item, one fsync; at most half the spare pool a batch, so that the writer can hand
        buffers back while the block is copied). Every full chunk is queued, even if the copy is
        interrupted (a fault keeps every logged sample)."""
        rows = np.asarray(rows)
        i, m = 0, rows.shape[0]
        batch = []
        try:
            while i < m:
                take = min(self.chunk - self._k, m - i)
                self._buf[self._k:self._k + take] = rows[i:i + take]
                self._k += take
                i += take
                self.samples += take
                if self._k == self.chunk:
                    self._hand_over(self.chunk, batch)
                    if len(batch) >= self._batch_chunks:
                        self._q.put(batch)
                        batch = []
        finally:
            if batch:
                self._q.put(batch)

    def close(self):
        """Write the partial chunk, wait for the writer, close the file. Idempotent."""
        if self._fh.closed:
            return
        if self._k:
            self._hand_over(self._k)
        self._q.put(None)
        self._thread.join()
        self._fh.close()
        if self._error is not None:
            raise IgenError(f"bench log {self.dir / SAMPLES}: {self._error}")


def read_log(log_dir):
    """``(columns, data (samples, columns))`` of a log directory, up to the last whole row."""
    log_dir = Path(log_dir)
    try:
        meta = json.loads((log_dir / COLUMNS).read_text())
        raw = np.fromfile(log_dir / SAMPLES, dtype="<f8")
    except (OSError, ValueError) as exc:
        raise IgenError(f"{log_dir}: not a readable bench log ({exc})") from None
    cols = meta["columns"]
    rows = raw.size // len(cols)
    return cols, raw[:rows * len(cols)].reshape(rows, len(cols))


def read_log_dict(log_dir) -> dict:
    """The log as ``{column: array}``."""
    cols, data = read_log(log_dir)
    return {c: data[:, k] for k, c in enumerate(cols)}
