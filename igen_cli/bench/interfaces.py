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

    The gyro measures the frame's angular velocity Omega in frame coordinates B (section II of the
    paper), the input of the rendering law (eq. 7-8) after the estimator's filter.

    Attributes
    ----------
    seq : int
        The sender's sequence counter *unwrapped* by the backend into a monotonic int (the
        firmware's counter wraps; the backend knows its width). The loop checks the gaps between
        consecutive ``seq`` and raises :class:`ImuSequenceGap` past
        ``bench.imu.max_sequence_gap``; a backend may also raise it itself.
    t : float
        Bench time of reception [s].
    gyro_rad_s : numpy.ndarray, shape (3,)
        Angular velocity [rad/s].
    accel_m_s2 : numpy.ndarray, shape (3,), or None
        Specific force [m/s^2], when the sensor streams it.
    """

    seq: int
    t: float
    gyro_rad_s: np.ndarray  # (3,)
    accel_m_s2: np.ndarray | None = None  # (3,) or None


@dataclass
class MotorState:
    """The state of all n motors at bench time ``t`` [s], at the joint (after the gearhead).

    Attributes
    ----------
    t : float
        Bench time [s].
    position_rad : numpy.ndarray, shape (n,)
        Joint angles q [rad], zero at activation (home), in the device's motor order.
    velocity_rad_s : numpy.ndarray, shape (n,)
        Joint speeds q_dot [rad/s] (the drive's units converted by the backend).
    current_A : numpy.ndarray, shape (n,)
        Motor currents [A].
    faults : tuple of str
        One string per active drive fault (empty tuple = all fine); a backend that sees a drive
        fault may either return it here (the loop raises :class:`DriveFault`) or raise itself.
    """

    t: float
    position_rad: np.ndarray  # (n,)
    velocity_rad_s: np.ndarray  # (n,)
    current_A: np.ndarray  # (n,)
    faults: tuple[str, ...] = ()


@dataclass
class MotorCommand:
    """One command for all n motors, at the joint. Either field may be None (= not commanded).

    When both are given the backend uses the mode it was configured for; torque then acts as a
    feed-forward if the drive supports it.

    Attributes
    ----------
    position_rad : numpy.ndarray, shape (n,), or None
        Joint angle targets [rad] for cyclic synchronous position (CSP).
    torque_Nm : numpy.ndarray, shape (n,), or None
        Joint torques [N m] for cyclic synchronous torque (CST): the motor torques of eq. (6) plus
        the position loops' output; the backend divides by ratio * efficiency (and Kt for a
        current).
    """

    position_rad: np.ndarray | None = None  # (n,)
    torque_Nm: np.ndarray | None = None  # (n,)


@dataclass
class FtSample:
    """One force/torque sample in the sensor frame, SI units.

    The measured torque is the one the user's hand applies, checked against eq. (5).

    Attributes
    ----------
    t : float
        Bench time [s].
    force_N : numpy.ndarray, shape (3,)
        Force [N].
    torque_Nm : numpy.ndarray, shape (3,)
        Torque [N m].
    seq : int
        The sensor's sequence number (0 if it has none).
    """

    t: float
    force_N: np.ndarray  # (3,)
    torque_Nm: np.ndarray  # (3,)
    seq: int = 0


# --------------------------------------------------------------------------- faults


class BenchFault(IgenError, RuntimeError):
    """A fault on the bench.

    Parameters
    ----------
    message : str
        What happened (defaults to ``kind``).
    **details
        Machine-readable details (``node=``, ``motor=``, ``state=``, ...), kept in ``details``.

    Attributes
    ----------
    code : int
        The exit status of ``igen run`` for this fault.
    kind : str
        A short stable name (log, JSON summary, tests).
    details : dict
        The keyword arguments given.
    """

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
        """Open ports; no motion, no streaming.

        Raises
        ------
        igen_cli.errors.IgenError
            The port, bus or device cannot be opened or refuses the setup (a message that names
            the ``bench:`` key to fix). A backend closes what it opened before raising.
        """

    @abc.abstractmethod
    def activate(self) -> None:
        """Enable drives / start streaming.

        Raises
        ------
        BenchFault
            The device did not come up (e.g. :class:`DriveFault`: a drive stuck outside
            "operation enabled").
        """

    @abc.abstractmethod
    def deactivate(self) -> None:
        """Safe state (zero torque / quick stop, stop streaming).

        Idempotent and safe on every fault path (after a partial configure, after an exception,
        twice in a row); it never raises for "already off" and logs what fails.
        """

    @abc.abstractmethod
    def cleanup(self) -> None:
        """Close ports. Idempotent; never raises (logs what fails)."""


class ImuBackend(_Lifecycle):
    """A gyro. ``read()`` returns the newest sample, or None if there is none new this tick."""

    @abc.abstractmethod
    def read(self) -> ImuSample | None:
        """The newest sample, without blocking (one call per loop tick).

        Returns
        -------
        ImuSample or None
            The newest sample, or None if none arrived since the last call.

        Raises
        ------
        ImuTimeout, ImuSequenceGap, ImuCrcError
            Stale data, lost samples, a CRC storm.
        """


class MotorBackend(_Lifecycle):
    """The n motors (gimbals then wheels, in the device's actuator order)."""

    @abc.abstractmethod
    def read(self) -> MotorState:
        """The newest state of every motor, without blocking (one call per loop tick).

        Returns
        -------
        MotorState
            Joint angles, speeds and currents in the device's motor order.

        Raises
        ------
        DriveFault, HeartbeatLost
            A drive in fault or silent.
        """

    @abc.abstractmethod
    def write(self, cmd: MotorCommand) -> None:
        """Send one command to every motor (applied at the next cycle); a no-op when not active.

        Parameters
        ----------
        cmd : MotorCommand
            Joint-side targets in the device's motor order.

        Raises
        ------
        DriveFault
            The command cannot be applied (e.g. a CSP drive given no position).
        """


class ForceTorqueBackend(_Lifecycle):
    """A force/torque sensor. ``read()`` returns the newest sample, or None if none new this tick."""

    @abc.abstractmethod
    def read(self) -> FtSample | None:
        """The newest sample, without blocking (one call per loop tick).

        Returns
        -------
        FtSample or None
            The newest sample, or None if none arrived since the last call.

        Raises
        ------
        FtTimeout, FtStatusError
            Stale data, or the sensor flags its data invalid.
        """
