"""The bench's hardware interfaces: what every backend (simulated or real) implements.

The loop (igen_cli/bench/loop.py) only talks to these three abstract classes, so the simulated
bench and the real devices share all the loop code and only the leaf differs (issue 6).

Lifecycle (modelled on ros2_control's hardware-interface lifecycle):

``configure()``   open ports / sockets / the CAN bus; no motion, no streaming yet.
``activate()``    enable the drives (CiA 402 "operation enabled") / start streaming.
``read()``        one non-blocking read per loop tick.
``write(cmd)``    motors only: one command per loop tick.
``deactivate()``  safe state: motors to zero torque (quick stop), streaming stopped. It MUST be
                  idempotent and safe to call from a fault path (after a partial configure, after
                  an exception in read/write, twice in a row): it never raises for "already off".
``cleanup()``     close ports; idempotent too.

Every time ``t`` in a sample is in seconds on the bench clock (the loop's clock, not wall time
of the device) unless a backend documents otherwise; the loop only uses differences.

Faults are :class:`BenchFault` subclasses. Each has an exit ``code`` (the process exit status of
``igen run``) and a ``kind`` (a short stable name used in the log, the JSON summary and tests).
Backends raise them from ``read``/``write``; the loop catches them, brings the motors to the safe
state within one period, flushes the log and exits with the fault's code and message.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from igen_cli.errors import IgenError

# --------------------------------------------------------------------------- samples


@dataclass
class ImuSample:
    """One gyro (and optionally accelerometer) sample, already in SI units, sensor frame = body frame.

    ``seq`` is the sender's sequence counter *unwrapped* by the backend into a monotonic int (the
    firmware's counter wraps; the backend knows its width). The loop checks the gaps between
    consecutive ``seq`` and raises :class:`ImuSequenceGap` past ``bench.imu.max_sequence_gap``; a
    backend may also raise it itself. ``t`` is the bench time of reception [s].
    """

    seq: int
    t: float
    gyro_rad_s: np.ndarray  # (3,)
    accel_m_s2: np.ndarray | None = None  # (3,) or None


@dataclass
class MotorState:
    """The state of all n motors at bench time ``t`` [s], at the joint (after the gearhead).

    ``faults`` holds one string per active drive fault (empty tuple = all fine); a backend that sees
    a drive fault may either return it here (the loop raises :class:`DriveFault`) or raise itself.
    """

    t: float
    position_rad: np.ndarray  # (n,)
    velocity_rad_s: np.ndarray  # (n,)
    current_A: np.ndarray  # (n,)
    faults: tuple[str, ...] = ()


@dataclass
class MotorCommand:
    """One command for all n motors, at the joint. Either field may be None (= not commanded).

    ``position_rad`` for cyclic synchronous position (CSP), ``torque_Nm`` for cyclic synchronous
    torque (CST, joint torque: the backend divides by ratio * efficiency * Kt for the current).
    When both are given the backend uses the mode it was configured for; torque then acts as a
    feed-forward if the drive supports it.
    """

    position_rad: np.ndarray | None = None  # (n,)
    torque_Nm: np.ndarray | None = None  # (n,)


@dataclass
class FtSample:
    """One force/torque sample in the sensor frame, SI units, at bench time ``t`` [s]."""

    t: float
    force_N: np.ndarray  # (3,)
    torque_Nm: np.ndarray  # (3,)
    seq: int = 0


# --------------------------------------------------------------------------- faults


class BenchFault(IgenError, RuntimeError):
    """A fault on the bench. ``code`` is the exit status of ``igen run``, ``kind`` a stable name."""

    code: int = 10
    kind: str = "bench-fault"

    def __init__(self, message: str = "", **details):
        self.details = details
        super().__init__(message or self.kind)


class ImuTimeout(BenchFault):
    """No new IMU sample for longer than the allowed staleness (stale or missing data)."""

    code, kind = 11, "imu-timeout"


class ImuSequenceGap(BenchFault):
    """IMU samples lost: the sequence counter jumped by more than the allowed gap."""

    code, kind = 12, "imu-sequence-gap"


class ImuCrcError(BenchFault):
    """Garbage on the IMU line: too many bad-CRC / unparsable frames in a row (a CRC storm)."""

    code, kind = 13, "imu-crc-error"


class DriveFault(BenchFault):
    """A motor drive reports a fault (CiA 402 'Fault' state, EMCY, over-current, ...)."""

    code, kind = 14, "drive-fault"


class HeartbeatLost(BenchFault):
    """A CANopen node's heartbeat was not received within its consumer time."""

    code, kind = 15, "heartbeat-lost"


class FtTimeout(BenchFault):
    """No new force/torque sample for longer than the allowed staleness."""

    code, kind = 16, "ft-timeout"


class LimitHit(BenchFault):
    """A command or state would exceed a gimbal range, a motor speed or a current limit."""

    code, kind = 17, "limit-hit"


class OverrunStorm(BenchFault):
    """Too many loop periods overrun in a row: the loop cannot keep its rate."""

    code, kind = 18, "overrun-storm"


class UserAbort(BenchFault):
    """The user stopped the run (Ctrl-C / KeyboardInterrupt)."""

    code, kind = 130, "user-abort"


class FtStatusError(BenchFault):
    """The Net F/T reports a non-zero status word (saturation, broken gauge, ...): its data are invalid."""

    code, kind = 19, "ft-status"


FAULTS: tuple[type[BenchFault], ...] = (
    ImuTimeout, ImuSequenceGap, ImuCrcError, DriveFault, HeartbeatLost, FtTimeout, LimitHit,
    OverrunStorm, FtStatusError, UserAbort,
)
"""Every fault kind, for documentation and tests."""


# --------------------------------------------------------------------------- backends


class _Lifecycle(abc.ABC):
    """The ros2_control-like lifecycle shared by every backend (see the module docstring)."""

    name: str = "backend"

    @abc.abstractmethod
    def configure(self) -> None:
        """Open ports; no motion, no streaming."""

    @abc.abstractmethod
    def activate(self) -> None:
        """Enable drives / start streaming."""

    @abc.abstractmethod
    def deactivate(self) -> None:
        """Safe state (zero torque / quick stop, stop streaming). Idempotent, never raises for 'off'."""

    @abc.abstractmethod
    def cleanup(self) -> None:
        """Close ports. Idempotent."""


class ImuBackend(_Lifecycle):
    """A gyro. ``read()`` returns the newest sample, or None if there is none new this tick."""

    @abc.abstractmethod
    def read(self) -> ImuSample | None:
        ...


class MotorBackend(_Lifecycle):
    """The n motors (gimbals then wheels, in the device's actuator order)."""

    @abc.abstractmethod
    def read(self) -> MotorState:
        ...

    @abc.abstractmethod
    def write(self, cmd: MotorCommand) -> None:
        ...


class ForceTorqueBackend(_Lifecycle):
    """A force/torque sensor. ``read()`` returns the newest sample, or None if none new this tick."""

    @abc.abstractmethod
    def read(self) -> FtSample | None:
        ...
