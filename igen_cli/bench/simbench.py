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
  low-pass filter as a first-order low-pass at ``dlpf_hz`` (group delay ``1/(2 pi f)``: 0.85 ms at
  188 Hz), output at ``sample_rate_hz``, delivered ``sensing_delay_ms`` later (the Arduino and the
  serial line), with an unwrapped sequence number.
* **Encoders**: ``encoder_counts_per_rev`` counts per motor revolution, so ``2 pi / (cpr ratio)`` rad
  at the joint; the drive's velocity is the difference of quantized positions over the period,
  low-passed at 200 Hz (a drive's velocity observer).
* **Drives** in current mode: joint torque ``= Kt * current * ratio * efficiency`` with the current
  clipped at the actuator's ``current_limit_A`` (devices without a ``motors:`` section get an ideal
  drive: ``Kt ratio eff = 1 N m/A`` and no current limit).
* **Mini40** pair on the handles, reported as one summed wrench in frame coordinates: torque
  resolution 1/4000 N m and force resolution 1/100 N (ATI Mini40 SI-40-2 counts), Gaussian noise of one
  count, quantized. The measured torque is the hand's, i.e. the user's torque on the frame (eq. 5).

Everything random comes from one ``numpy.random.default_rng(seed)``: a run is deterministic.

Fault injection (``faults={kind: t_s}``, for tests and for rehearsing the fault path): ``imu-timeout``
(no more samples), ``imu-sequence-gap`` (10 samples lost), ``imu-crc-error`` (every frame fails its
CRC from then on), ``drive-fault`` (drive 1 reports over-current), ``heartbeat-lost``,
``ft-timeout`` (no more F/T samples), ``limit-hit`` (the first gimbal's encoder reads past its range),
``overrun-storm`` (every tick stalls 1.5 periods), ``user-abort`` (a KeyboardInterrupt, as Ctrl-C).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from ..errors import IgenError
from .interfaces import (FAULTS, ForceTorqueBackend, FtSample, HeartbeatLost, ImuBackend, ImuCrcError,
                         ImuSample, MotorBackend, MotorCommand, MotorState)
from .plant import Plant

GYRO_SENSITIVITY = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
"""MPU6050 gyro sensitivity, LSB per deg/s, by full-scale range in deg/s (datasheet table 6.1)."""
GYRO_NOISE_DENSITY = 0.005          # deg/s/sqrt(Hz), MPU6050 datasheet
GYRO_BIAS_SIGMA_DEG_S = 1.0
MINI40_TORQUE_COUNT = 1.0 / 4000    # N m
MINI40_FORCE_COUNT = 1.0 / 100      # N
VELOCITY_OBSERVER_HZ = 200.0
HAND_FREQUENCY_HZ = 15.0            # natural frequency of the hand model with the device's inertia
HAND_DAMPING = 0.7
FADE_IN_S = 0.3                     # the hand's motion fades in over this time

FAULT_KINDS = tuple(f.kind for f in FAULTS)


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
        self.kt = np.array([a.motor["torque_constant_Nm_per_A"] * a.ratio * a.efficiency if a else 1.0
                            for a in acts])
        self.i_max = np.array([a.current_limit_A if a else np.inf for a in acts])
        self.range = np.array([a.range_rad if a and a.range_rad else np.inf for a in acts])
        refl = np.array([a.reflected_inertia_kg_m2 if a else 0.0 for a in acts])
        cpr = float(config["motors"]["encoder_counts_per_rev"])
        self.enc_res = np.array([2 * np.pi / (cpr * (a.ratio if a else 1.0)) for a in acts])
        I_ref = float(np.trace(device.reference_inertia)) / 3
        w = 2 * np.pi * HAND_FREQUENCY_HZ
        q0 = np.zeros(n) if q0 is None else np.asarray(q0, float)
        qd0 = np.zeros(n) if qd0 is None else np.asarray(qd0, float)
        self.plant = Plant(tree, refl, I_ref * w * w, 2 * HAND_DAMPING * I_ref * w, q0, qd0)
        self.current = np.zeros(n)          # drive currents held until the next write
        self.enabled = False
        self.safe_at = None                 # bench time of the last deactivate
        self.t = 0.0                        # plant time
        imu = config["imu"]
        self.gyro_range = float(imu["gyro_range_deg_s"])
        self.lsb = GYRO_SENSITIVITY[int(self.gyro_range)]
        self.imu_rate = float(imu["sample_rate_hz"])
        self.dlpf_alpha = 1.0 - np.exp(-2 * np.pi * imu["dlpf_hz"] * self.h)
        self.gyro_sigma = GYRO_NOISE_DENSITY * np.sqrt(self.imu_rate / 2)
        self.gyro_bias = self.rng.normal(0.0, GYRO_BIAS_SIGMA_DEG_S, 3)
        self.gyro_lp = np.zeros(3)
        self.delay = float(config["sensing_delay_ms"]) * 1e-3
        self._imu_next = 0.0
        self._imu_seq = 0
        self._imu_queue = deque()
        self._backends = {"imu": SimImu(self), "motors": SimMotors(self), "ft": SimFt(self)}

    # ------------------------------------------------------------------ plant
    def backend(self, part):
        return self._backends[part]

    def fault_active(self, kind):
        t = self.faults.get(kind)
        return t is not None and self.clock.now() >= t - 1e-12

    def _wref(self, t):
        """The hand's target angular velocity: the scenario motion, faded in over ``FADE_IN_S`` with a
        smoothstep (a user does not start at full speed; a velocity step would be a torque impulse)."""
        tm = t - self.motion_start_s
        if tm < 0:
            return np.zeros(3)
        s = min(tm / FADE_IN_S, 1.0)
        return (s * s * (3 - 2 * s)) * np.asarray(self.motion(tm)[0], dtype=float)

    def _wrefs(self, t0):
        """``_wref`` at t0, t0 + h/2, t0 + h in one vectorized call of the motion."""
        ts = t0 + np.array([0.0, 0.5, 1.0]) * self.h - self.motion_start_s
        if ts[2] < 0:
            return np.zeros((3, 3))
        s = np.clip(ts / FADE_IN_S, 0.0, 1.0)
        w = np.asarray(self.motion(np.maximum(ts, 0.0))[0], dtype=float)
        return (s * s * (3 - 2 * s) * (ts >= 0))[:, None] * w

    def sync(self):
        """Integrate the plant up to the clock, sampling the gyro on the way."""
        target = self.clock.now()
        while self.t + self.h <= target + 1e-12:
            t0 = self.t
            wrefs = self._wrefs(t0)
            tau_m = np.clip(self.current, -self.i_max, self.i_max) * self.kt if self.enabled else np.zeros(self.n)
            self.plant.step(tau_m, wrefs, self.h)
            self.t = t0 + self.h
            self.gyro_lp += self.dlpf_alpha * (np.degrees(self.plant.omega) - self.gyro_lp)
            if self.t >= self._imu_next - 1e-12:
                self._sample_gyro()
                self._imu_next += 1.0 / self.imu_rate

    def _sample_gyro(self):
        raw = self.gyro_lp + self.gyro_bias + self.rng.normal(0.0, self.gyro_sigma, 3)
        counts = np.clip(np.round(raw * self.lsb), -32768, 32767)
        self._imu_seq += 1
        self._imu_queue.append((self._imu_seq, self.t + self.delay, np.radians(counts / self.lsb)))

    def stall(self):
        """Injected overrun: the tick takes 1.5 periods."""
        dt = 1.5 / self.rate
        if hasattr(self.clock, "advance"):
            self.clock.advance(dt)
        else:
            time.sleep(dt)


class SimImu(ImuBackend):
    name = "sim-mpu6050"

    def __init__(self, bench):
        self.b = bench
        self._bad = 0

    def configure(self):
        pass

    def activate(self):
        pass

    def read(self):
        b = self.b
        if b.fault_active("user-abort"):
            raise KeyboardInterrupt
        if b.fault_active("overrun-storm"):
            b.stall()
        b.sync()
        now = b.clock.now()
        out = None
        while b._imu_queue and b._imu_queue[0][1] <= now + 1e-12:
            seq, t, gyro = b._imu_queue.popleft()
            if b.fault_active("imu-crc-error"):
                self._bad += 1          # a frame that fails its CRC is dropped by the parser
                if self._bad >= b.cfg["imu"]["crc_storm_frames"]:
                    raise ImuCrcError(f"IMU: {self._bad} frames in a row failed their CRC")
                continue
            self._bad = 0
            if b.fault_active("imu-timeout"):
                continue
            if b.fault_active("imu-sequence-gap"):
                b._imu_seq += 10
                b.faults.pop("imu-sequence-gap")
            out = ImuSample(seq=seq, t=t, gyro_rad_s=gyro)
        return out

    def deactivate(self):
        pass

    def cleanup(self):
        pass


class SimMotors(MotorBackend):
    name = "sim-drives"

    def __init__(self, bench):
        self.b = bench
        self._vel = np.zeros(bench.n)
        self._prev = None

    def configure(self):
        pass

    def activate(self):
        self.b.enabled = True
        self.b.safe_at = None

    def read(self):
        b = self.b
        if b.fault_active("heartbeat-lost"):
            raise HeartbeatLost("drive 1 (node 1): heartbeat not received within its consumer time")
        b.sync()
        pos = np.round(b.plant.q / b.enc_res) * b.enc_res
        if b.fault_active("limit-hit"):
            k = int(np.argmax(np.isfinite(b.range))) if np.isfinite(b.range).any() else 0
            pos[k] = (b.range[k] if np.isfinite(b.range[k]) else 2 * np.pi) + 0.05
        t = b.t
        if self._prev is not None and t > self._prev[0]:
            dt = t - self._prev[0]
            raw = (pos - self._prev[1]) / dt
            a = 1.0 - np.exp(-2 * np.pi * VELOCITY_OBSERVER_HZ * dt)
            self._vel += a * (raw - self._vel)
        elif self._prev is None:
            self._vel = b.plant.q_dot.copy()
        self._prev = (t, pos)
        cur = np.clip(b.current, -b.i_max, b.i_max) if b.enabled else np.zeros(b.n)
        faults = ("drive 1: over-current (injected)",) if b.fault_active("drive-fault") else ()
        return MotorState(t=t, position_rad=pos, velocity_rad_s=self._vel.copy(), current_A=cur, faults=faults)

    def write(self, cmd: MotorCommand):
        b = self.b
        if not b.enabled or cmd.torque_Nm is None:
            return
        b.current = np.asarray(cmd.torque_Nm, dtype=float) / b.kt

    def deactivate(self):
        b = self.b
        b.current = np.zeros(b.n)
        if b.enabled or b.safe_at is None:
            b.safe_at = b.clock.now()
        b.enabled = False

    def cleanup(self):
        pass


class SimFt(ForceTorqueBackend):
    name = "sim-mini40"

    def __init__(self, bench):
        self.b = bench
        self._seq = 0

    def configure(self):
        pass

    def activate(self):
        pass

    def read(self):
        b = self.b
        b.sync()
        if b.fault_active("ft-timeout"):
            return None
        self._seq += 1
        tq = b.plant.tau_hand + b.rng.normal(0.0, MINI40_TORQUE_COUNT, 3)
        f = b.rng.normal(0.0, MINI40_FORCE_COUNT, 3)
        return FtSample(t=b.t, force_N=np.round(f / MINI40_FORCE_COUNT) * MINI40_FORCE_COUNT,
                        torque_Nm=np.round(tq / MINI40_TORQUE_COUNT) * MINI40_TORQUE_COUNT, seq=self._seq)

    def deactivate(self):
        pass

    def cleanup(self):
        pass
