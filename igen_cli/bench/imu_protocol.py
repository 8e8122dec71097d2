"""The IMU serial protocol: binary frames from the Arduino Uno + MPU6050 sketch (firmware/imu_mpu6050).

The paper's bench (section IV-A, Fig. 6) reads the frame's angular velocity Omega (the input of
eq. 5 and eq. 8) from an MPU6050 through an Arduino Uno and a serial line. This module is the byte
format only (no I/O), so the firmware, the host backend (:mod:`igen_cli.bench.imu_serial`), the
simulated bench and the tests share one definition.

Frame (little-endian, the AVR's native order; firmware/README.md has the byte table)::

    0      1      2..3     4..7      8      9..14          15..20 (if accel)   last 2
    0xA5   0x5A   seq u16  t_us u32  cfg    gyro x,y,z i16  accel x,y,z i16     CRC-16/CCITT

* ``cfg``: bits 0-1 gyro FS_SEL, bits 2-3 accel AFS_SEL, bits 4-6 DLPF_CFG, bit 7 accel present.
  The sensitivity travels with every frame, so the host never converts with a stale range.
* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor; check value of
  ``b"123456789"`` is 0x29B1) over bytes 2 .. end-3 (everything between the sync word and the CRC).
* Length: 17 bytes (gyro only) or 23 bytes (gyro + accel).

Host-to-device commands are 4 bytes: ``0xC5, opcode, value, opcode ^ value ^ 0xFF`` (see
:func:`encode_command`); the device applies them and the next frames' ``cfg`` byte shows the result.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

import numpy as np

from ..control.sensors import GYRO_LSB_PER_DPS, GYRO_RANGES_DPS  # noqa: F401 (the MPU6050's datasheet figures)
from ..errors import IgenValueError

SYNC = b"\xa5\x5a"
HEADER = struct.Struct("<2sHIB")  # sync, seq, t_us, cfg
GYRO_ONLY_LEN = HEADER.size + 6 + 2  # 17
WITH_ACCEL_LEN = HEADER.size + 12 + 2  # 23
MAX_FRAME_LEN = WITH_ACCEL_LEN

ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
"""MPU6050 accelerometer sensitivity for AFS_SEL 0..3 (+-2, 4, 8, 16 g), datasheet table 6.2."""
STANDARD_GRAVITY = 9.80665

COMMAND_START = 0xC5
CMD_GYRO_RANGE, CMD_ACCEL_RANGE, CMD_DLPF, CMD_RATE_DIV, CMD_ACCEL_ON, CMD_STREAM = (
    ord("G"), ord("A"), ord("L"), ord("D"), ord("X"), ord("S"))


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE. ``binascii.crc_hqx`` is this CRC (poly 0x1021, not reflected) with the
    initial value as its argument, in C: ~1 us per frame instead of ~25 us for the Python loop."""
    return binascii.crc_hqx(data, crc)


def crc16_ccitt_bitwise(data: bytes, crc: int = 0xFFFF) -> int:
    """The same CRC as the firmware's loop, bit by bit (reference for the tests)."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def frame_length(cfg: int) -> int:
    return WITH_ACCEL_LEN if cfg & 0x80 else GYRO_ONLY_LEN


def make_cfg(gyro_fs_sel: int = 0, accel_fs_sel: int = 0, dlpf_cfg: int = 1, accel: bool = False) -> int:
    """The ``cfg`` byte of a frame."""
    if not (0 <= gyro_fs_sel <= 3 and 0 <= accel_fs_sel <= 3 and 0 <= dlpf_cfg <= 6):
        raise IgenValueError("FS_SEL and AFS_SEL are 0..3, DLPF_CFG 0..6")
    return gyro_fs_sel | accel_fs_sel << 2 | dlpf_cfg << 4 | (0x80 if accel else 0)


def encode_frame(seq: int, t_us: int, gyro_counts, accel_counts=None, gyro_fs_sel: int = 0,
                 accel_fs_sel: int = 0, dlpf_cfg: int = 1) -> bytes:
    """One frame, as the firmware sends it (for tests and the simulator)."""
    cfg = make_cfg(gyro_fs_sel, accel_fs_sel, dlpf_cfg, accel_counts is not None)
    body = HEADER.pack(SYNC, seq & 0xFFFF, t_us & 0xFFFFFFFF, cfg)
    body += struct.pack("<3h", *(int(c) for c in gyro_counts))
    if accel_counts is not None:
        body += struct.pack("<3h", *(int(c) for c in accel_counts))
    return body + struct.pack("<H", crc16_ccitt(body[2:]))


def encode_command(opcode: int, value: int) -> bytes:
    """A 4-byte host-to-device command (the firmware ignores it unless the check byte matches)."""
    if not (0 <= value <= 255):
        raise IgenValueError("command value is one byte")
    return bytes((COMMAND_START, opcode, value, opcode ^ value ^ 0xFF))


def gyro_fs_sel_for(range_dps: float) -> int:
    """FS_SEL for a full scale of 250, 500, 1000 or 2000 deg/s."""
    try:
        return GYRO_RANGES_DPS.index(int(range_dps))
    except ValueError:
        raise IgenValueError(f"MPU6050 gyro full scale must be one of {GYRO_RANGES_DPS} deg/s, "
                         f"got {range_dps}") from None


def rate_divider_for(sample_rate_hz: float, dlpf_cfg: int) -> int:
    """SMPLRT_DIV for ``sample_rate_hz``: rate = gyro output rate / (1 + div); the gyro output rate
    is 8 kHz with the DLPF off (DLPF_CFG 0) and 1 kHz otherwise. Raises if the rate is not reachable."""
    base = 8000.0 if dlpf_cfg == 0 else 1000.0
    div = round(base / sample_rate_hz) - 1
    if not (0 <= div <= 255) or abs(base / (1 + div) - sample_rate_hz) > 1e-6 * sample_rate_hz:
        raise IgenValueError(f"the MPU6050 samples at {base:g}/(1+div) Hz (div 0..255) with this DLPF "
                         f"setting; {sample_rate_hz:g} Hz is not one of those rates")
    return div


def max_frame_rate_hz(baud: float, frame_len: int, bits_per_byte: int = 10) -> float:
    """Frames per second a UART line carries at ``baud`` (8N1: 10 bits per byte)."""
    return baud / (bits_per_byte * frame_len)


@dataclass(frozen=True)
class ImuFrame:
    """One decoded frame. ``seq`` is unwrapped (monotonic), ``t_s`` the device's clock unwrapped [s];
    ``lost`` is how many frames went missing just before this one (a sequence gap)."""

    seq: int
    t_s: float
    cfg: int
    gyro_counts: tuple
    accel_counts: tuple | None
    lost: int = 0

    @property
    def gyro_fs_sel(self) -> int:
        return self.cfg & 0x03

    @property
    def accel_fs_sel(self) -> int:
        return (self.cfg >> 2) & 0x03

    @property
    def dlpf_cfg(self) -> int:
        return (self.cfg >> 4) & 0x07

    def gyro_rad_s(self) -> np.ndarray:
        """Omega in rad/s: counts / (LSB per deg/s of the frame's own FS_SEL), to radians."""
        return np.radians(np.array(self.gyro_counts, float) / GYRO_LSB_PER_DPS[self.gyro_fs_sel])

    def accel_m_s2(self) -> np.ndarray | None:
        if self.accel_counts is None:
            return None
        return np.array(self.accel_counts, float) / ACCEL_LSB_PER_G[self.accel_fs_sel] * STANDARD_GRAVITY


class FrameParser:
    """Incremental frame parser: feed it arbitrary byte chunks, get the complete valid frames.

    * Resynchronizes after garbage: bytes before a sync word are dropped (``skipped_bytes``).
    * A frame whose CRC fails is counted (``crc_errors``, ``bad_in_a_row``) and only its first sync
      byte is dropped, so a real frame that starts inside the bad one is still found.
    * A false sync in garbage whose claimed frame is still incomplete does not hold back a complete
      valid frame that starts at a later sync (found by the hypothesis test: garbage ``A5 5A``).
    * Sequence numbers (u16) and device timestamps (u32 microseconds) are unwrapped; a jump of the
      sequence number is reported per frame (``ImuFrame.lost``) and in total (``lost_frames``).
    It never raises on input bytes: deciding what is a fault is the backend's job.
    """

    def __init__(self):
        self._buf = bytearray()
        self.frames = 0
        self.crc_errors = 0
        self.bad_in_a_row = 0
        self.skipped_bytes = 0
        self.lost_frames = 0
        self.gaps = 0
        self._last_seq = None  # unwrapped
        self._last_t_us = None  # unwrapped

    def feed(self, data: bytes) -> list[ImuFrame]:
        buf = self._buf
        buf.extend(data)
        out = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # keep a trailing 0xA5: it may be the first half of the next sync word
                keep = 1 if n > pos and buf[n - 1] == SYNC[0] else 0
                self.skipped_bytes += n - pos - keep
                pos = n - keep
                break
            self.skipped_bytes += start - pos
            if n - start < HEADER.size:
                pos = start
                break
            length = frame_length(buf[start + 8])
            if n - start < length:
                # A false sync in garbage can claim bytes of the real frame behind it; rather than
                # wait for more data, accept a complete valid frame that starts at a later sync.
                later = self._later_valid(start)
                if later is None:
                    pos = start
                    break
                self.skipped_bytes += later - start
                pos = later
                continue
            frame = bytes(buf[start:start + length])
            if not self._crc_ok(frame):
                self.crc_errors += 1
                self.bad_in_a_row += 1
                self.skipped_bytes += 1
                pos = start + 1
                continue
            out.append(self._decode(frame))
            pos = start + length
        del buf[:pos]
        return out

    @staticmethod
    def _crc_ok(frame) -> bool:
        (crc,) = struct.unpack_from("<H", frame, len(frame) - 2)
        return crc == crc16_ccitt(bytes(frame[2:-2]))

    def _later_valid(self, start: int) -> int | None:
        """Start of a complete, CRC-valid frame at a sync after ``start``, or None."""
        buf, n = self._buf, len(self._buf)
        nxt = buf.find(SYNC, start + 1)
        while 0 <= nxt and n - nxt >= HEADER.size:
            length = frame_length(buf[nxt + 8])
            if n - nxt >= length and self._crc_ok(buf[nxt:nxt + length]):
                return nxt
            nxt = buf.find(SYNC, nxt + 1)
        return None

    def _decode(self, frame: bytes) -> ImuFrame:
        _, seq16, t32, cfg = HEADER.unpack_from(frame)
        gyro = struct.unpack_from("<3h", frame, HEADER.size)
        accel = struct.unpack_from("<3h", frame, HEADER.size + 6) if cfg & 0x80 else None
        lost = 0
        if self._last_seq is None:
            seq = seq16
            t_us = t32
        else:
            step = (seq16 - self._last_seq) & 0xFFFF
            seq = self._last_seq + step
            lost = step - 1 if step > 0 else 0
            t_us = self._last_t_us + ((t32 - self._last_t_us) & 0xFFFFFFFF)
        if lost:
            self.gaps += 1
            self.lost_frames += lost
        self._last_seq, self._last_t_us = seq, t_us
        self.frames += 1
        self.bad_in_a_row = 0
        return ImuFrame(seq=seq, t_s=t_us * 1e-6, cfg=cfg, gyro_counts=gyro, accel_counts=accel, lost=lost)
