"""The simulated bench: one shared plant, and the IMU, motor and F/T backends that read and drive it.

Same interfaces as the real devices (:mod:`igen_cli.bench.interfaces`), so ``igen run`` runs the same
loop code with only this leaf swapped (the ros2_control "mock hardware" idea).

* **Plant**: the device's full forward dynamics (:mod:`igen_cli.bench.plant`, RK4 at the loop rate),
  held by the user's hand: a stiff spring-damper pulling the frame toward the scenario motion. The
  hand holds still during the start-up (bias calibration, wheel spin-up) and moves from
  ``motion_start_s`` on.
* **MPU6050** gyro: full scale +-250/500/1000/2000 deg/s with 131/65.5/32.8/16.4 LSB/(deg/s),
  white noise of density 0.005 deg/s/sqrt(Hz) (datasheet), a constant seeded bias (zero-rate offset,
  sigma 1 deg/s here; the datasheet allows +-20), int16 quantization and saturation, the digital
  low-pass filter with the register map's delay for the setting nearest ``dlpf_hz`` (1.9 ms at 188
  Hz: a first-order low-pass at the bandwidth, 0.85 ms, then 1.05 ms of dead time;
  :mod:`igen_cli.control.gyro_dlpf`), output at ``sample_rate_hz``, delivered ``sensing_delay_ms``
  later (the Arduino and the serial line), with an unwrapped sequence number.
* **Encoders**: ``encoder_counts_per_rev`` counts per motor revolution, so ``2 pi / (cpr ratio)`` rad
  at the joint; the drive's velocity is the difference of quantized positions over the period,
  low-passed at 200 Hz (a drive's velocity observer).
* **Drives** in current mode: joint torque ``= Kt * current * ratio * efficiency`` with the current
  clipped at the actuator's ``current_limit_A`` (devices without a ``motors:`` section get an ideal
  drive: ``Kt ratio eff = 1 N m/A`` and no current limit).
* **Mini40** pair on the handles, reported as one summed wrench in frame coordinates: torque
  resolution 1/4000 N m and force resolution 1/100 N (ATI Mini40 SI-40-2 counts), Gaussian noise of one
  count, quantized. The measured torque is the hand's, i.e. the user's torque on the frame (eq. 5).

A plant that is not the model (``igen run DEVICE --plant TRUE_DEVICE``, issue 13): the bench is
built from TRUE_DEVICE (its tree, actuators and ``bench:`` sensor settings) while the controller keeps
DEVICE, and TRUE_DEVICE's ``bench:`` imperfections are applied (:mod:`igen_cli.sim.imperfections`):
joint friction subtracted from the drives' torques at every plant step, the gyro reading
``R_imu Omega`` (misaligned IMU), the F/T reading ``scale tau + offset``, its ``sensing_delay_ms``.

Everything random comes from one ``numpy.random.default_rng(seed)``: a run is deterministic. The
standard normals are drawn in blocks and consumed in order (:class:`_Normals`): the same numbers in
the same order as one draw per sample.

Cost: the per-tick arithmetic (plant RK4, DLPF, quantization, encoders, F/T counts) is in small
numba kernels and the hand's target ``Omega_ref`` is evaluated for blocks of steps at once, so the
simulated bench costs ~20 us a tick (DGG) instead of ~80 us in numpy on 3-vectors.

Fault injection (``faults={kind: t_s}``, for tests and for rehearsing the fault path): ``imu-timeout``
(no more samples), ``imu-sequence-gap`` (10 samples lost), ``imu-crc-error`` (every frame fails its
CRC from then on), ``drive-fault`` (drive 1 reports over-current), ``heartbeat-lost``,
``ft-timeout`` (no more F/T samples), ``ft-status`` (the F/T reports a saturated gauge), ``limit-hit`` (the first gimbal's encoder reads past its range),
``overrun-storm`` (every tick stalls 1.5 periods), ``user-abort`` (a KeyboardInterrupt, as Ctrl-C).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from ..model.jitcache import njit
from ..config.units import deg_to_rad, rad_to_deg
from ..control.gyro_dlpf import dlpf_setting
from ..control.hand import HAND_DAMPING, HAND_FREQUENCY_HZ   # the one hand: the loops are designed for it
from ..errors import IgenError
from .interfaces import (FAULTS, ForceTorqueBackend, FtSample, FtStatusError, HeartbeatLost, ImuBackend,
                         ImuCrcError, ImuSample, MotorBackend, MotorCommand, MotorState)
from ..sim.imperfections import Imperfections
from ..control.sensors import (GYRO_BIAS_SIGMA_DEG_S, GYRO_LSB_PER_DPS, GYRO_NOISE_DENSITY,  # noqa: F401
                               GYRO_RANGES_DPS, MINI40_FORCE_COUNT, MINI40_TORQUE_COUNT, VELOCITY_OBSERVER_HZ,
                               encoder_resolution_rad, gyro_lsb, gyro_sigma_deg_s)
from ..device import drive_torque_constants, reflected_inertia
from ..sim.precheck import FADE_IN_S, fade_in  # the hand's fade-in: the pre-check integrates the same motion
from .plant import Plant, _rk4


WREF_BLOCK = 256                    # plant steps whose Omega_ref is evaluated in one motion call
NORMAL_BLOCK = 4096                 # standard normals drawn at a time

FAULT_KINDS = tuple(f.kind for f in FAULTS)

_JIT = dict(cache=True, error_model="numpy", nogil=True)
_JIT_NO_NRT = dict(_JIT, _nrt=False)
_DEG = rad_to_deg(1.0)              # np.degrees / np.radians factors (config/units.py)
_RAD = deg_to_rad(1.0)


@njit(**_JIT)
def _drive_outputs(current, i_max, kt, enabled, out):
    """Drives in current mode: ``out[0]`` = the currents they apply (clipped at ``i_max``; zero when
    disabled), ``out[1]`` = the joint torques ``Kt ratio eff * current``."""
    for k in range(current.shape[0]):
        c = min(max(current[k], -i_max[k]), i_max[k]) if enabled else 0.0
        out[0, k] = c
        out[1, k] = c * kt[k] if enabled else 0.0


def dlpf_coefficients(dlpf_hz, h):
    """``(alpha, ramp, m, frac, size)`` of :func:`_dlpf` for the MPU6050 setting nearest ``dlpf_hz``
    (:func:`~igen_cli.control.gyro_dlpf.dlpf_setting`) stepped every ``h`` s; ``size``: the length
    of its state array."""
    st = dlpf_setting(dlpf_hz)
    tau, dead = st.tau_s, st.dead_time_s / h
    alpha = 1.0 - np.exp(-h / tau)
    m = int(np.floor(dead + 1e-9))
    return alpha, 1.0 - tau * alpha / h, float(m), max(dead - m, 0.0), 6 + 3 * (m + 2)


@njit(**_JIT)
def _write_drive(torque, kt, i_max, enabled, current, out):
    """``SimMotors.write``: the held current commands ``current = torque / (Kt ratio eff)``, in
    place, then :func:`_drive_outputs` into ``out``."""
    for k in range(torque.shape[0]):
        current[k] = torque[k] / kt[k]
    _drive_outputs(current, i_max, kt, enabled, out)


@njit(**_JIT)
def _dlpf(y, lp, alpha, ramp, m, frac):
    """The gyro's DLPF on ``Omega`` (``y[4:7]`` of the plant state), in deg/s, in place: a first-order
    low-pass then a pure delay of ``(m + frac)`` steps (control/gyro_dlpf.py: the register map's
    delay). ``lp = [output (3), the last step's input (3), the low-pass's state now, 1, ... m + 1
    steps ago (3 each)]``.

    The low-pass is exact for an input linear over the step (first-order hold: ``alpha = 1 -
    exp(-h / tau)``, ``ramp = 1 - tau alpha / h``), so it lags a ramp by its continuous ``tau``; the
    delay interpolates linearly between the stored steps. The former update ``lp += alpha (x_new -
    lp)`` with ``tau`` = 0.85 ms and no dead time lagged 0.44 ms at 1 kHz where the sensor's register
    map gives 1.9 ms: the simulated gyro was 1.5 ms fresher than a real MPU6050."""
    k = int(m)
    for j in range(k + 1, 0, -1):               # age the history one step
        for a in range(3):
            lp[6 + 3 * j + a] = lp[6 + 3 * (j - 1) + a]
    for a in range(3):
        x = y[4 + a] * _DEG
        x0 = lp[3 + a]
        z = lp[6 + a]
        lp[6 + a] = z + alpha * (x0 - z) + ramp * (x - x0)
        lp[3 + a] = x
        lp[a] = (1.0 - frac) * lp[6 + 3 * k + a] + frac * lp[6 + 3 * (k + 1) + a]


@njit(**_JIT)
def _gyro_counts(lp, bias, z, sigma, lsb, out):
    """One MPU6050 reading into ``out`` (rad/s): DLPF output + bias + white noise ``sigma z``,
    quantized to int16 counts of ``1/lsb`` deg/s and saturated."""
    for a in range(3):
        counts = min(max(np.rint((lp[a] + bias[a] + sigma * z[a]) * lsb), -32768.0), 32767.0)
        out[a] = (counts / lsb) * _RAD


@njit(**_JIT)
def _encoders(y, n, res, out):
    """Quantized joint angles: ``round(q / res) * res`` (``q = y[7:7+n]``)."""
    for i in range(n):
        out[i] = np.rint(y[7 + i] / res[i]) * res[i]


@njit(**_JIT)
def _velocity_observer(pos, prev, vel, dt, a):
    """The drive's velocity: difference of quantized positions over ``dt``, low-passed (gain ``a``)."""
    for i in range(pos.shape[0]):
        vel[i] += a * ((pos[i] - prev[i]) / dt - vel[i])


@njit(**_JIT)
def _ft_counts(tau_hand, z, c_torque, c_force, torque, force):
    """The Mini40 pair's summed wrench: one count of Gaussian noise, quantized to counts
    (torque noise ``z[0:3]``, force noise ``z[3:6]``; no force is applied)."""
    for a in range(3):
        torque[a] = np.rint((tau_hand[a] + c_torque * z[a]) / c_torque) * c_torque
        force[a] = np.rint((c_force * z[3 + a]) / c_force) * c_force


SYNC_STEPS = 16
"""Plant steps at most per :func:`_sync_steps` call (its gyro-sample buffers' length)."""


@njit(**_JIT_NO_NRT)
def _sync_steps(ti, tf, refl, fwd, buf, y, tau_m, wblock, i0, max_steps, t, pt, target, h, K, D, tau_hand, work,
                gyro_lp, dlpf, imu_next, imu_dt, R, use_R, bias, normals, nk, sigma, lsb, delay, lp_tmp,
                out_t, out_g):
    """``SimBench.sync``'s steps in one call: up to ``max_steps`` plant RK4 steps while ``t + h <=
    target`` (``wblock[2 i : 2 i + 3]`` the hand's Omega_ref of the ``i``-th, ``i`` from ``i0``),
    the DLPF after each, a gyro reading (``R`` applied when ``use_R``, the normals from ``nk``) into
    ``out_t`` (delivery time) / ``out_g`` whenever the sample time ``imu_next`` is reached. Returns
    ``(steps, t, plant t, imu_next, samples, nk)``; ``fwd`` the plant's forward dynamics
    (:attr:`Plant.forward <igen_cli.bench.plant.Plant.forward>`). The same kernels, in the same
    order, as the compiled bench loop's ``fastloop._sync``."""
    steps = 0
    m = 0
    while steps < max_steps and t + h <= target:
        i = 2 * (i0 + steps)
        _rk4(ti, tf, refl, fwd, buf, y, tau_m, wblock[i:i + 3], K, D, h, tau_hand, work)
        pt += h
        t += h
        steps += 1
        _dlpf(y, gyro_lp, dlpf[0], dlpf[1], dlpf[2], dlpf[3])
        if t >= imu_next - 1e-12:
            if use_R:
                for a in range(3):
                    lp_tmp[a] = R[a, 0] * gyro_lp[0] + R[a, 1] * gyro_lp[1] + R[a, 2] * gyro_lp[2]
                _gyro_counts(lp_tmp, bias, normals[nk:nk + 3], sigma, lsb, out_g[m])
            else:
                _gyro_counts(gyro_lp, bias, normals[nk:nk + 3], sigma, lsb, out_g[m])
            nk += 3
            out_t[m] = t + delay
            m += 1
            imu_next += imu_dt
    return steps, t, pt, imu_next, m, nk


def _warmup(n):
    """Call every kernel of this module once on scratch data: numba loads each from its cache on its
    first call (tens of ms), which must not happen in the loop's first ticks."""
    z3, zn, y = np.zeros(3), np.zeros(n), np.zeros(11 + 2 * n)
    _drive_outputs(zn, np.ones(n), np.ones(n), True, np.zeros((2, n)))
    _write_drive(zn, np.ones(n), np.ones(n), True, np.zeros(n), np.zeros((2, n)))
    _dlpf(y, np.zeros(12), 0.5, 0.5, 0.0, 0.5)
    _gyro_counts(z3, z3, z3, 1.0, 131.0, np.zeros(3))
    _encoders(y, n, np.ones(n), np.zeros(n))
    _velocity_observer(zn, zn, np.zeros(n), 1e-3, 0.5)
    _ft_counts(z3, np.zeros(6), 1.0, 1.0, np.zeros(3), np.zeros(3))


class _Normals:
    """Standard normals from ``rng`` drawn ``NORMAL_BLOCK`` at a time and handed out in order (the
    same sequence as drawing them one call at a time)."""

    def __init__(self, rng):
        self.rng = rng
        self.z = rng.standard_normal(NORMAL_BLOCK)
        self.k = 0

    def reserve(self, m):
        """``(z, k)``: at least ``m`` normals from ``z[k]`` on (drawn as :meth:`take` would: the
        same sequence); the caller advances :attr:`k` by what it used."""
        if self.k + m > self.z.size:
            self.z = np.concatenate([self.z[self.k:], self.rng.standard_normal(NORMAL_BLOCK)])
            self.k = 0
        return self.z, self.k

    def take(self, m):
        k = self.k
        if k + m > self.z.size:
            self.z = np.concatenate([self.z[k:], self.rng.standard_normal(NORMAL_BLOCK)])
            k = 0
        self.k = k + m
        return self.z[k:k + m]


class SimBench:
    """One simulated bench: the plant, its clock, the sensor models, and the three backends.

    ``clock`` has ``now()`` (bench seconds) and, for the virtual clock, ``advance(dt)``; the plant is
    integrated lazily up to ``clock.now()`` whenever a backend reads, under the last written torques
    (zero-order hold, as a drive holds its current between two commands).
    """

    def __init__(self, device, motion, clock, config, *, q0=None, qd0=None, motion_start_s=0.0,
                 seed=0, faults=None, substeps=1):
        self.device, self.motion, self.clock, self.cfg = device, motion, clock, config
        tree = device.tree
        n = self.n = tree.n_motors
        self.rng = np.random.default_rng(seed)
        self.rate = float(config["loop_rate_hz"])
        self.h = 1.0 / (self.rate * substeps)
        self.motion_start_s = float(motion_start_s)
        bad = sorted(set(faults or {}) - set(FAULT_KINDS))
        if bad:
            raise IgenError(f"unknown fault kind(s) {bad}; kinds are {', '.join(FAULT_KINDS)}")
        self.faults = dict(faults or {})
        acts = [device.actuators.get(m) for m in tree.motors]
        self.kt = drive_torque_constants(device)
        self.i_max = np.array([a.current_limit_A if a else np.inf for a in acts])
        self.range = np.array([a.range_rad if a and a.range_rad else np.inf for a in acts])
        refl = reflected_inertia(device)
        self.enc_res = encoder_resolution_rad(device, config)
        I_ref = float(np.trace(device.reference_inertia)) / 3
        w = 2 * np.pi * HAND_FREQUENCY_HZ
        q0 = np.zeros(n) if q0 is None else np.asarray(q0, float)
        qd0 = np.zeros(n) if qd0 is None else np.asarray(qd0, float)
        self.plant = Plant(tree, refl, I_ref * w * w, 2 * HAND_DAMPING * I_ref * w, q0, qd0)
        self.current = np.zeros(n)          # drive currents held until the next write
        self.drive_current = np.zeros(n)    # the currents the drives apply, and
        self.tau_m = np.zeros(n)            # the joint torques they make (see _drive)
        self.enabled = False
        self.safe_at = None                 # bench time of the last deactivate
        self.t = 0.0                        # plant time
        imu = config["imu"]
        self.gyro_range = float(imu["gyro_range_deg_s"])
        self.lsb = gyro_lsb(self.gyro_range)
        self.imu_rate = float(imu["sample_rate_hz"])
        self.dlpf_alpha, self.dlpf_ramp, self.dlpf_m, self.dlpf_frac, size = dlpf_coefficients(imu["dlpf_hz"], self.h)
        self.gyro_sigma = gyro_sigma_deg_s(self.imu_rate)
        self.gyro_bias = self.rng.normal(0.0, GYRO_BIAS_SIGMA_DEG_S, 3)
        self.normals = _Normals(self.rng)
        self.gyro_lp = np.zeros(size)         # DLPF output, last input, history (_dlpf)
        self._dlpf_coef = np.array([self.dlpf_alpha, self.dlpf_ramp, self.dlpf_m, self.dlpf_frac])
        self.delay = float(config["sensing_delay_ms"]) * 1e-3
        self.imperfect = Imperfections.from_config(config, tree.motors)
        self._friction = self.imperfect.has_friction
        R = self.imperfect.R_imu
        self._R_imu = None if np.array_equal(R, np.eye(3)) else R
        self._ft_exact = self.imperfect.ft_scale == 1.0 and not np.any(self.imperfect.ft_offset_Nm)
        self._imu_next = 0.0
        self._imu_seq = 0
        self._imu_queue = deque()
        self._steps = 0                     # plant steps taken (plant time self.t, summed step by step)
        self._wblock = np.zeros((2 * WREF_BLOCK + 1, 3))
        self._wblock_k0 = None              # first step of the block of Omega_ref
        self._backends = {"imu": SimImu(self), "motors": SimMotors(self), "ft": SimFt(self)}
        # _sync_steps's constants and buffers
        self._imu_dt = 1.0 / self.imu_rate
        self._eye = np.eye(3)
        self._R = None if self._R_imu is None else np.ascontiguousarray(self._R_imu, dtype=float)
        self._lp_tmp = np.zeros(3)
        self._out_t = np.zeros(SYNC_STEPS)
        self._out_g = np.zeros((SYNC_STEPS, 3))
        _warmup(n)
        self._warm_sync()

    def _warm_sync(self):
        """Load :func:`_sync_steps` from numba's cache now (one step on copies: the state is untouched)."""
        p = self.plant
        ti, tf, refl = p._kargs
        _sync_steps(ti, tf, refl, p.forward, p._buf.copy(), p.y.copy(), np.zeros(self.n), np.zeros((3, 3)), 0, 1, 0.0, 0.0,
                    1.0, 1e-3, p.K, p.D, np.zeros(3), np.zeros_like(p.work), np.zeros_like(self.gyro_lp), self._dlpf_coef, 0.0, 1e-3,
                    self._eye, False, np.zeros(3), np.zeros(3), 0, 1.0, 131.0, 0.0, np.zeros(3),
                    np.zeros(SYNC_STEPS), np.zeros((SYNC_STEPS, 3)))


    # ------------------------------------------------------------------ plant
    def backend(self, part):
        return self._backends[part]

    def fault_active(self, kind):
        if not self.faults:
            return False
        t = self.faults.get(kind)
        return t is not None and self.clock.now() >= t - 1e-12

    def _wref_many(self, t):
        """The hand's target angular velocity at the times ``t (m,)`` (one vectorized call of the
        motion): the scenario motion, faded in over ``FADE_IN_S`` with a smoothstep (a user does not
        start at full speed; a velocity step would be a torque impulse)."""
        ts = t - self.motion_start_s
        if ts[-1] < 0:
            return np.zeros((t.size, 3))
        w = np.asarray(self.motion(np.maximum(ts, 0.0))[0], dtype=float)
        return fade_in(ts, FADE_IN_S)[0][:, None] * w        # zero before the start (u clipped at 0)

    def _wrefs(self, k):
        """``Omega_ref`` at the start, middle and end of plant step ``k`` (a (3, 3) view), from a
        block of ``WREF_BLOCK`` steps evaluated at once on the half-step grid ``j h / 2``."""
        k0 = self._wblock_k0
        if k0 is None or not k0 <= k < k0 + WREF_BLOCK:
            k0 = self._wblock_k0 = k
            j = np.arange(2 * k, 2 * (k + WREF_BLOCK) + 1)
            self._wblock = np.ascontiguousarray(self._wref_many(j * (0.5 * self.h)))
        i = 2 * (k - k0)
        return self._wblock[i:i + 3]

    def _drive(self):
        """The drives' currents (clipped) and joint torques for the held current commands
        (``Kt ratio eff * clip(i, +-i_max)``, zero when disabled): recomputed whenever the commands
        or the enable state change."""
        out = np.empty((2, self.n))
        _drive_outputs(self.current, self.i_max, self.kt, self.enabled, out)
        self.drive_current, self.tau_m = out

    def sync(self):
        """Integrate the plant up to the clock, sampling the gyro on the way: the steps in compiled
        calls (:func:`_sync_steps`, up to the end of the current block of Omega_ref; one step a
        call with joint friction, whose torque is numpy arithmetic on the speeds of that step)."""
        target = self.clock.now() + 1e-12
        h = self.h
        if self.t + h > target:
            return
        plant = self.plant
        ti, tf, refl = plant._kargs
        R = self._R_imu
        while self.t + h <= target:
            k = self._steps
            self._wrefs(k)
            left = min(SYNC_STEPS, self._wblock_k0 + WREF_BLOCK - k)
            if self._friction:
                left = 1
                tau = np.ascontiguousarray(self.tau_m - self.imperfect.friction(plant.q_dot))
            else:
                tau = self.tau_m
            z, nk = self.normals.reserve(3 * left)
            steps, self.t, plant.t, self._imu_next, m, self.normals.k = _sync_steps(
                ti, tf, refl, plant.forward, plant._buf, plant.y, tau, self._wblock, k - self._wblock_k0, left, self.t,
                plant.t, target, h, plant.K, plant.D, plant.tau_hand, plant.work, self.gyro_lp, self._dlpf_coef,
                self._imu_next, self._imu_dt, self._R if R is not None else self._eye, R is not None,
                self.gyro_bias, z, nk, self.gyro_sigma, self.lsb, self.delay, self._lp_tmp, self._out_t, self._out_g)
            self._steps = k + steps
            for j in range(m):
                self._imu_seq += 1
                self._imu_queue.append((self._imu_seq, float(self._out_t[j]), self._out_g[j].copy()))

    def stall(self):
        """Injected overrun: the tick takes 1.5 periods."""
        dt = 1.5 / self.rate
        if hasattr(self.clock, "advance"):
            self.clock.advance(dt)
        else:
            time.sleep(dt)


class _SimPart:
    """A leaf of the simulated bench: nothing to open, enable or close (the lifecycle's no-ops);
    every leaf reads the one shared plant ``bench``."""

    def __init__(self, bench):
        self.b = bench

    def configure(self):
        pass

    def activate(self):
        pass

    def deactivate(self):
        pass

    def cleanup(self):
        pass


class SimImu(_SimPart, ImuBackend):
    name = "sim-mpu6050"

    def __init__(self, bench):
        super().__init__(bench)
        self._bad = 0

    def read(self):
        b = self.b
        faulty = bool(b.faults)             # no injected fault: none of the checks (the real-time tick)
        if faulty:
            if b.fault_active("user-abort"):
                raise KeyboardInterrupt
            if b.fault_active("overrun-storm"):
                b.stall()
        b.sync()
        queue = b._imu_queue
        if not queue:
            return None
        now = b.clock.now()
        out = None
        while queue and queue[0][1] <= now + 1e-12:
            seq, t, gyro = queue.popleft()
            if faulty and b.fault_active("imu-crc-error"):
                self._bad += 1          # a frame that fails its CRC is dropped by the parser
                if self._bad >= b.cfg["imu"]["crc_storm_frames"]:
                    raise ImuCrcError(f"IMU: {self._bad} frames in a row failed their CRC")
                continue
            self._bad = 0
            if faulty:
                if b.fault_active("imu-timeout"):
                    continue
                if b.fault_active("imu-sequence-gap"):
                    b._imu_seq += 10
                    b.faults.pop("imu-sequence-gap")
            out = ImuSample(seq=seq, t=t, gyro_rad_s=gyro)
        return out


class SimMotors(_SimPart, MotorBackend):
    name = "sim-drives"

    def __init__(self, bench):
        super().__init__(bench)
        self._vel = np.zeros(bench.n)
        self._prev = None

    def activate(self):
        self.b.enabled = True
        self.b.safe_at = None
        self.b._drive()

    def read(self):
        b = self.b
        faulty = bool(b.faults)
        if faulty and b.fault_active("heartbeat-lost"):
            raise HeartbeatLost("drive 1 (node 1): heartbeat not received within its consumer time")
        b.sync()
        pos = np.empty(b.n)
        _encoders(b.plant.y, b.n, b.enc_res, pos)
        if faulty and b.fault_active("limit-hit"):
            k = int(np.argmax(np.isfinite(b.range))) if np.isfinite(b.range).any() else 0
            pos[k] = (b.range[k] if np.isfinite(b.range[k]) else 2 * np.pi) + 0.05
        t = b.t
        if self._prev is not None and t > self._prev[0]:
            dt = t - self._prev[0]
            _velocity_observer(pos, self._prev[1], self._vel, dt,
                               1.0 - math.exp(-2 * math.pi * VELOCITY_OBSERVER_HZ * dt))
        elif self._prev is None:
            self._vel = b.plant.q_dot.copy()
        self._prev = (t, pos)
        faults = ("drive 1: over-current (injected)",) if faulty and b.fault_active("drive-fault") else ()
        return MotorState(t=t, position_rad=pos, velocity_rad_s=self._vel.copy(), current_A=b.drive_current.copy(),
                          faults=faults)

    def write(self, cmd: MotorCommand):
        b = self.b
        if not b.enabled or cmd.torque_Nm is None:
            return
        out = np.empty((2, b.n))
        _write_drive(np.ascontiguousarray(cmd.torque_Nm, dtype=float), b.kt, b.i_max, b.enabled, b.current, out)
        b.drive_current, b.tau_m = out

    def deactivate(self):
        b = self.b
        b.current = np.zeros(b.n)
        if b.enabled or b.safe_at is None:
            b.safe_at = b.clock.now()
        b.enabled = False
        b._drive()


class SimFt(_SimPart, ForceTorqueBackend):
    name = "sim-mini40"

    def __init__(self, bench):
        super().__init__(bench)
        self._seq = 0

    def read(self):
        b = self.b
        b.sync()
        if b.faults and b.fault_active("ft-timeout"):
            return None
        if b.faults and b.fault_active("ft-status"):
            raise FtStatusError("F/T sensor: status 0x00020000, a gauge saturated (injected)")
        self._seq += 1
        torque, force = np.empty(3), np.empty(3)
        tau = b.plant.tau_hand
        if not b._ft_exact:
            tau = b.imperfect.ft_scale * tau + b.imperfect.ft_offset_Nm
        _ft_counts(tau, b.normals.take(6), MINI40_TORQUE_COUNT, MINI40_FORCE_COUNT, torque, force)
        return FtSample(t=b.t, force_N=force, torque_Nm=torque, seq=self._seq)
