"""Bad samples in a gyroscope log: found, reported with their time and size, never used silently.

:func:`check_samples` returns the samples to use and a list of issues (``{kind, t_s, ...}``, the
``motion.issues`` of ``summary.json``). What each kind is and what igen does with it by default:

``non_finite``      a rate that is missing (an empty cell, a last row cut short) or not finite (nan,
                    inf): the sample is dropped (a longer run of them leaves a gap, below).
``duplicate_time``  a time stamp equal to the previous one: the repeated sample is dropped.
``non_monotonic``   a time stamp before the previous one (a clock step, a merged file): dropped.
``outlier``         a rate beyond the sensor's full scale (when known; else beyond 4000 deg/s), or a Hampel-type test: a block
                    of 1-3 samples each of which departs from the line joining its two neighbours (a)
                    by more than 10 robust deviations of the rate's second difference (1.4826 x the
                    median |x_i - (x_i-1 + x_i+1)/2| over the 11 samples around, or over the whole log
                    if larger: the local scale of motion + noise, so a burst of real vibration sets
                    its own scale), (b) by more than that line rises or falls (a spike goes and comes
                    back; a hand stopping dead is a step, not an outlier) and (c) by more than 0.1 rad/s.
                    The 1-3 samples that start or end the log, with a neighbour on one side only, are
                    tested against the line through the next two samples, extrapolated, with a
                    floor of 1 rad/s for (c) (a hand starting or stopping hard is not a spike).
                    Dropped; the smooth interpolant bridges it (at an end, the log starts or ends
                    at the next sample).
``gap``             two samples further apart than 3 median sample periods. Bridged (with a warning)
                    up to ``max_gap_s`` (default 0.05 s: shorter than half the period of the 5 Hz top of
                    the hand-motion band); a longer gap refuses the log, since bridging it would invent
                    the motion.
``clipped``         3 or more consecutive samples of one axis stuck at that axis's largest or smallest
                    value, beyond 2 rad/s (or at the sensor's full scale when known): a saturated
                    sensor. Kept (nothing better is known), warned.

Dropped samples are refused in bulk: more than ``max_drop_fraction`` (1 %) of the samples dropped
means the log, not a few samples, is bad. ``strict=True`` refuses a log with any issue.
"""

from __future__ import annotations

import numpy as np

from .motion_io import MotionLogError

GAP_PERIODS = 3.0
"""A step longer than this many median sample periods is a gap."""
MAX_GAP_S = 0.05
"""Default longest gap bridged (with a warning); a longer one refuses the log."""
HAMPEL_K = 10.0
"""Robust deviations (of the local second difference) beyond which a sample is an outlier."""
HAMPEL_FLOOR_RAD_S = 0.1
"""Departures below this are never outliers (harmless after the low-pass; avoids flagging a quiet,
quantized log whose robust scale is ~0)."""
SCALE_WINDOW = 5
"""Half-width (samples) of the running robust scale: short, so that a burst of real vibration (a
knock on the device) sets its own scale; long enough that a 3-sample spike cannot move its median."""
END_FLOOR_RAD_S = 1.0
"""At the log's first or last 1-3 samples, departures below this are never outliers: with a
neighbour on one side only, a spike cannot be told from a hand starting or stopping hard by its
coming back, so only a departure no hand makes in one sample period (100 rad/s^2 over 10 ms) counts
(the corrupt end samples seen: 20 rad/s and more)."""
CLIP_RUN = 3
"""Consecutive equal samples at an axis's extreme that make a clipped stretch."""
PLAUSIBLE_RAD_S = float(np.radians(4000.0))
"""Without a known full scale, the outlier limit: no hand-held MEMS gyro reads beyond 4000 deg/s
(consumer parts stop at 2000), so a longer corrupt block that the 1-3-sample test cannot see is
still caught (``--motion-range-dps`` sets a real sensor's full scale)."""
CLIP_MIN_RAD_S = 2.0
"""Without a known full scale, a plateau below this is not taken for saturation."""
MAX_DROP_FRACTION = 0.01


def _where(source, line):
    return f"{source}:{int(line)}"


def _robust_scale(x, half):
    """1.4826 x the running median of |x| over ``2 half + 1`` samples (edges: nearest)."""
    from scipy.ndimage import median_filter
    return 1.4826 * median_filter(np.abs(x), size=(2 * half + 1,) + (1,) * (np.ndim(x) - 1), mode="nearest")


def _block_scores(x, scale):
    """For blocks of 1 to 3 consecutive samples: how far *every* sample of the block departs (same
    sign) from the straight line joining the samples on either side, in robust deviations, when it
    departs more than that line rises or falls (a spike goes and comes back; a step, such as a hand
    stopping dead, does not). Returns ``(score, departure)`` per sample and axis (the largest over
    the blocks holding it)."""
    n = x.shape[0]
    score = np.zeros_like(x)
    dep = np.zeros_like(x)
    for m in (1, 2, 3):
        if n < m + 2:
            continue
        before, after = x[:n - m - 1], x[m + 1:]
        rise = np.abs(after - before)
        r = [x[1 + j:n - m + j] - (before + (after - before) * (j + 1) / (m + 1)) for j in range(m)]
        same = np.all([np.sign(rj) == np.sign(r[0]) for rj in r], axis=0)
        least = np.min(np.abs(r), axis=0)
        s = scale[1:n - m]
        z = np.where(same & (least > rise) & (least > HAMPEL_FLOOR_RAD_S), least / s, 0.0)
        for j in range(m):
            _keep_larger(score, dep, slice(1 + j, n - m + j), z, r[j])
    return score, dep


def _end_scores(x, scale, suspect):
    """:func:`_block_scores` for the blocks of 1 to 3 samples that start or end the log, which have
    a neighbour on one side only: how far every sample of the block departs (same sign) from the line
    through the two samples after it (before it, at the end), extrapolated, in robust deviations of
    the interior test scaled by the extrapolation's reach (``m + 1`` samples: the residual of a line
    extrapolated one sample is twice the second difference the scale measures), when it departs by
    more than the line rises over the block. Why: a corrupt first or last sample has no sample beyond
    it to come back to, and the interior test never looked at it (a 20 rad/s first sample of a
    0.5 rad/s hand log passed, even with ``--strict``). ``suspect`` (per sample): already an outlier
    by the interior test; a line through such a sample is no reference (a spike at the second
    sample would make the first look bad). Returns ``(score, departure)``."""
    n = x.shape[0]
    score = np.zeros_like(x)
    dep = np.zeros_like(x)
    for flip in (False, True):
        y, sc, sus = (x[::-1], scale[::-1], suspect[::-1]) if flip else (x, scale, suspect)
        sco, de = (score[::-1], dep[::-1]) if flip else (score, dep)      # views: written through
        for m in (1, 2, 3):
            if n < m + 2 or sus[m] or sus[m + 1]:
                continue
            a, b = y[m], y[m + 1]
            r = [y[j] - (a - (b - a) * (m - j)) for j in range(m)]
            same = np.all([np.sign(rj) == np.sign(r[0]) for rj in r], axis=0)
            least = np.min(np.abs(r), axis=0)
            rise = np.abs(b - a) * m
            z = np.where(same & (least > rise) & (least > END_FLOOR_RAD_S), least / ((m + 1) * sc[m]), 0.0)
            for j in range(m):
                _keep_larger(sco, de, j, z, r[j])
    return score, dep


def _keep_larger(score, dep, rows, z, r):
    """Where ``z`` beats ``score[rows]``, take it and its departure ``r`` (in place; the largest
    score over the blocks holding a sample is its score)."""
    take = z > score[rows]
    score[rows] = np.where(take, z, score[rows])
    dep[rows] = np.where(take, r, dep[rows])


def find_outliers(t, omega, range_rad_s=None):
    """``(mask, issues)``: samples beyond the sensor's range or failing the Hampel test (module doc)."""
    n = t.size
    bad = np.zeros(n, bool)
    issues = []
    if range_rad_s is not None:
        over = np.abs(omega) > range_rad_s * (1 + 1e-9)
        for i in np.flatnonzero(over.any(1)):
            k = int(np.argmax(np.abs(omega[i])))
            issues.append({"kind": "outlier", "test": "range", "t_s": float(t[i]), "index": int(i),
                           "axis": "xyz"[k], "value_rad_s": float(omega[i, k]), "limit_rad_s": float(range_rad_s)})
        bad |= over.any(1)
    if n >= 2 * SCALE_WINDOW + 1 and not bad.all():     # all beyond range: nothing to test against
        x = omega.copy()
        if bad.any():        # out-of-range samples: replaced by their neighbours before the robust test
            good = np.flatnonzero(~bad)
            for k in range(3):
                x[bad, k] = np.interp(t[bad], t[good], omega[good, k])
        d2 = np.zeros_like(x)
        d2[1:-1] = x[1:-1] - 0.5 * (x[:-2] + x[2:])
        scale = np.maximum(_robust_scale(d2, SCALE_WINDOW), 1.4826 * np.median(np.abs(d2), axis=0))
        scale = np.maximum(scale, 1e-12)
        score, dep = _block_scores(x, scale)
        end, end_dep = _end_scores(x, scale, (score > HAMPEL_K).any(1))
        take = end > score
        score, dep = np.where(take, end, score), np.where(take, end_dep, dep)
        hit = score > HAMPEL_K
        for i in np.flatnonzero(hit.any(1) & ~bad):
            k = int(np.argmax(score[i]))
            issues.append({"kind": "outlier", "test": "hampel", "t_s": float(t[i]), "index": int(i),
                           "axis": "xyz"[k], "value_rad_s": float(omega[i, k]),
                           "expected_rad_s": float(omega[i, k] - dep[i, k]), "deviations": float(score[i, k])})
        bad |= hit.any(1)
    return bad, issues


def find_clipping(t, omega, range_rad_s=None):
    """Stretches of >= CLIP_RUN samples stuck at an axis's largest or smallest value (or beyond 0.999
    of the sensor's full scale when known). Without a known range, only plateaus at |rate| >=
    CLIP_MIN_RAD_S count (the smallest MEMS full scale, 125 deg/s: a quiet axis's repeated
    quantized maximum is not saturation)."""
    issues = []
    for k in range(3):
        x = omega[:, k]
        if x.size == 0:
            continue
        if range_rad_s is not None:
            at = np.abs(x) >= 0.999 * range_rad_s
        else:
            hi, lo = float(x.max()), float(x.min())
            tol = 1e-9 * max(abs(hi), abs(lo), 1e-300)
            at = ((np.abs(x - hi) <= tol) & (hi >= CLIP_MIN_RAD_S)) | ((np.abs(x - lo) <= tol) & (lo <= -CLIP_MIN_RAD_S))
        for sign in (1.0, -1.0):          # runs of consecutive flagged samples of one sign
            mask = np.concatenate([[False], at & (np.sign(x) == sign), [False]])
            edges = np.flatnonzero(np.diff(mask.astype(np.int8)))
            for i, j in zip(edges[::2], edges[1::2] - 1):
                if j - i + 1 >= CLIP_RUN:
                    issues.append({"kind": "clipped", "t_s": float(t[i]), "index": int(i), "axis": "xyz"[k],
                                   "value_rad_s": float(x[i]), "samples": int(j - i + 1),
                                   "duration_s": float(t[j] - t[i])})
    return issues


def check_samples(t, omega, lines=None, source="<array>", range_rad_s=None, max_gap_s=MAX_GAP_S,
                  strict=False, max_drop_fraction=MAX_DROP_FRACTION):
    """Check a gyroscope log's samples: time stamps, outliers, clipping, gaps (module doc).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times [s].
    omega : array_like, shape (N, 3)
        Angular rates [rad/s].
    lines : array_like of int, optional
        The file line of every sample (issues then carry a ``line``).
    source : str, optional
        The log's name in messages.
    range_rad_s : float, optional
        The sensor's full scale [rad/s] (clipping and out-of-range samples).
    max_gap_s : float, optional
        The longest gap bridged [s].
    strict : bool, optional
        Any issue at all is an error.
    max_drop_fraction : float, optional
        The largest fraction of samples that may be dropped.

    Returns
    -------
    t, omega : numpy.ndarray
        The samples to use (bad ones dropped).
    issues : list of dict
        Every issue found (``kind``, ``line``, ...; :func:`describe_issue` prints one).

    Raises
    ------
    igen_cli.sim.motion_io.MotionLogError
        A gap longer than ``max_gap_s``, too many dropped samples, or (``strict``) any issue.
    """
    t = np.asarray(t, float)
    omega = np.asarray(omega, float)
    n = t.size
    lines = np.arange(2, n + 2) if lines is None else np.asarray(lines)
    issues = []
    # 0. missing or non-finite rates: dropped
    finite = np.isfinite(omega).all(1) if n else np.ones(0, bool)
    for i in np.flatnonzero(~finite):
        issues.append({"kind": "non_finite", "t_s": float(t[i]), "index": int(i),
                       "axes": "".join(a for a, ok in zip("xyz", np.isfinite(omega[i])) if not ok)})
    # 1. time stamps: keep a strictly increasing sequence, drop repeats and steps back
    keep = finite.copy()
    last = -np.inf
    for i in range(n):
        if not finite[i]:
            continue
        if t[i] > last:
            last = t[i]
            continue
        keep[i] = False
        if t[i] == last:
            issues.append({"kind": "duplicate_time", "t_s": float(t[i]), "index": i})
        else:
            issues.append({"kind": "non_monotonic", "t_s": float(t[i]), "index": i, "back_s": float(last - t[i])})
    idx = np.flatnonzero(keep)
    # 2. outliers (on the ordered samples)
    bad, found = find_outliers(t[idx], omega[idx], PLAUSIBLE_RAD_S if range_rad_s is None else range_rad_s)
    for item in found:
        item["index"] = int(idx[item["index"]])
    issues += found
    used = idx[~bad]                 # clipping among the samples kept (a dropped block is not a plateau)
    clipped = find_clipping(t[used], omega[used], range_rad_s)
    for item in clipped:
        item["index"] = int(used[item["index"]])
    issues += clipped
    gaps = []
    if idx.size >= 2:            # 3. gaps between the samples the log has (a dropped outlier is bridged, not a gap)
        ts = t[idx]
        steps = np.diff(ts)
        period = float(np.median(steps))
        gaps = [{"kind": "gap", "t_s": float(ts[i]), "index": int(idx[i]), "duration_s": float(steps[i]),
                 "periods": float(steps[i] / period)} for i in np.flatnonzero(steps > GAP_PERIODS * period)]
    idx = idx[~bad]
    issues += gaps
    for item in issues:
        item["line"] = int(lines[item["index"]])
    issues.sort(key=lambda it: (it["t_s"], it["kind"]))
    dropped = n - idx.size
    # a gap too long to bridge first: refused whatever --strict says (its message then is not "bridged")
    too_long = [g for g in gaps if g["duration_s"] > max_gap_s]
    if too_long:
        g = too_long[0]
        inside = [it for it in issues if it["kind"] == "non_finite"
                  and g["t_s"] < it["t_s"] < g["t_s"] + g["duration_s"]]
        raise MotionLogError(f"{_where(source, g['line'])}: gap of {g['duration_s']:.4g} s after t = {g['t_s']:.4g} s "
                             f"({g['periods']:.0f} sample periods"
                             + (f"; {len(inside)} rows there have missing or non-finite rates" if inside else "")
                             + f"); igen bridges gaps up to {max_gap_s:g} s and "
                             "will not invent the motion of a longer one: cut the log there, or raise "
                             "--motion-max-gap (scenario key motion.max_gap_s)")
    if strict and issues:
        first = issues[0]
        raise MotionLogError(f"{_where(source, first['line'])}: {len(issues)} bad-sample issue(s) and --strict; "
                             f"first: {describe_issue(first)}")
    drops = [it for it in issues if it["kind"] in DROPPED_KINDS]
    if dropped > max(1.0, max_drop_fraction * n):      # one bad sample is dropped in any log (a 60-row
        #                                                  log whose last row was cut short was refused)
        raise MotionLogError(f"{_where(source, drops[0]['line'])}: {_refusal(drops[0])}; {dropped} of {n} samples are "
                             f"bad (more than {100 * max_drop_fraction:g} %): the log is refused, fix or cut it")
    if idx.size < 8:
        raise MotionLogError((f"{_where(source, drops[0]['line'])}: {_refusal(drops[0])}; " if drops else f"{source}: ")
                             + f"need at least 8 usable samples of the rates, got {idx.size}")
    return t[idx], omega[idx], issues


DROPPED_KINDS = ("outlier", "duplicate_time", "non_monotonic", "non_finite")
"""The issues whose sample is dropped (a gap is bridged, a clipped stretch kept)."""


def _refusal(item) -> str:
    """A dropped sample's issue as the reason a log is refused."""
    if item["kind"] == "non_monotonic":
        return f"time must increase strictly (t = {item['t_s']:g} s after {item['t_s'] + item['back_s']:g} s)"
    return describe_issue(item)


def describe_issue(item) -> str:
    """One line for the terminal table."""
    k = item["kind"]
    if k == "outlier":
        if item.get("test") == "range":
            return (f"outlier at t = {item['t_s']:.4f} s: {item['axis']} = {item['value_rad_s']:.4g} rad/s beyond "
                    f"the sensor's range {item['limit_rad_s']:.4g} rad/s (dropped)")
        return (f"outlier at t = {item['t_s']:.4f} s: {item['axis']} = {item['value_rad_s']:.4g} rad/s, neighbours "
                f"~{item['expected_rad_s']:.4g} ({item['deviations']:.0f} robust deviations; dropped)")
    if k == "gap":
        return f"gap at t = {item['t_s']:.4f} s: {item['duration_s']:.4g} s ({item['periods']:.1f} periods; bridged)"
    if k == "non_finite":
        return f"missing or non-finite rate ({item['axes']}) at t = {item['t_s']:.6g} s (sample dropped)"
    if k == "duplicate_time":
        return f"duplicate time t = {item['t_s']:.6g} s (sample dropped)"
    if k == "non_monotonic":
        return f"time steps back at t = {item['t_s']:.6g} s by {item['back_s']:.4g} s (sample dropped)"
    if k == "clipped":
        return (f"clipped at t = {item['t_s']:.4f} s: {item['axis']} stuck at {item['value_rad_s']:.4g} rad/s "
                f"for {item['samples']} samples (kept)")
    return str(item)
