"""IMU backend: the paper's MPU6050 on an Arduino Uno, streaming binary frames over a serial port.

The frames (sequence number, device timestamp, raw gyro, CRC) are defined in
:mod:`igen_cli.bench.imu_protocol` and produced by ``firmware/imu_mpu6050``. This backend opens the
port with pyserial's ``serial_for_url`` (so ``loop://`` and ``socket://`` URLs work as well as
``/dev/ttyACM0``), reads without blocking once per loop tick, and turns line problems into faults:

* no valid frame for ``timeout_ms``                      -> :class:`ImuTimeout`
* more than ``max_sequence_gap`` frames lost at once      -> :class:`ImuSequenceGap`
* ``crc_storm_frames`` bad-CRC frames in a row            -> :class:`ImuCrcError`

Config (the validated ``bench.imu`` section, see README, the real bench): ``url``, ``baud``,
``sample_rate_hz``, ``gyro_range_deg_s``, ``dlpf_hz``, ``timeout_ms``, ``max_sequence_gap``,
``crc_storm_frames`` and ``options`` (``accel``, ``startup_timeout_s``, ``send_config``,
``max_line_load``).
"""

from __future__ import annotations

import logging
import time

from ..control.gyro_dlpf import dlpf_cfg_for
from ..errors import IgenError, IgenValueError
from . import imu_protocol as proto
from .interfaces import ImuBackend, ImuCrcError, ImuSample, ImuSequenceGap, ImuTimeout

logger = logging.getLogger("igen.bench.imu")

DEFAULT_OPTIONS = {"accel": False, "startup_timeout_s": 3.0, "send_config": True, "max_line_load": 0.9}


class SerialImu(ImuBackend):
    """MPU6050 frames over a serial line (Arduino Uno firmware in ``firmware/imu_mpu6050``).

    ``clock`` is the bench clock (default :func:`time.monotonic`); sample times ``t`` are the
    reception times on that clock. The device's own timestamp of the newest frame is
    ``last_frame.t_s``.
    """

    name = "serial-imu"

    def __init__(self, config: dict, device=None, *, clock=time.monotonic):
        cfg = dict(config)
        opts = {**DEFAULT_OPTIONS, **(cfg.get("options") or {})}
        unknown = set(opts) - set(DEFAULT_OPTIONS)
        if unknown:
            raise IgenError(f"bench.imu.options: unknown keys {sorted(unknown)}; "
                            f"valid are {sorted(DEFAULT_OPTIONS)}")
        if not cfg.get("url"):
            raise IgenError("bench.imu.url: the serial backend needs a port, e.g. /dev/ttyACM0 or loop://")
        self.url = cfg["url"]
        self.baud = int(cfg.get("baud", 115200))
        self.sample_rate_hz = float(cfg.get("sample_rate_hz", 1000.0))
        try:
            self.gyro_fs_sel = proto.gyro_fs_sel_for(cfg.get("gyro_range_deg_s", 250))
            self.dlpf_cfg = dlpf_cfg_for(float(cfg.get("dlpf_hz", 188.0)))
            self.rate_div = proto.rate_divider_for(self.sample_rate_hz, self.dlpf_cfg)
        except ValueError as exc:
            raise IgenValueError(f"bench.imu: {exc}") from None
        self.accel = bool(opts["accel"])
        self.frame_len = proto.WITH_ACCEL_LEN if self.accel else proto.GYRO_ONLY_LEN
        line_max = proto.max_frame_rate_hz(self.baud, self.frame_len)
        if self.sample_rate_hz > opts["max_line_load"] * line_max:
            raise IgenError(
                f"bench.imu: {self.sample_rate_hz:g} frames/s of {self.frame_len} bytes need "
                f"{self.sample_rate_hz * self.frame_len * 10:.0f} baud (8N1), more than "
                f"{opts['max_line_load']:.0%} of {self.baud} baud (at most {int(line_max)} frames/s); "
                "raise bench.imu.baud (500000 and 1000000 are exact on the Uno) or lower sample_rate_hz")
        self.timeout_s = float(cfg.get("timeout_ms", 20.0)) * 1e-3
        self.max_gap = int(cfg.get("max_sequence_gap", 5))
        self.crc_storm = int(cfg.get("crc_storm_frames", 20))
        self.startup_timeout_s = float(opts["startup_timeout_s"])
        self.send_config = bool(opts["send_config"])
        self.clock = clock
        self.port = None
        self.parser = proto.FrameParser()
        self.last_frame: proto.ImuFrame | None = None
        self._last_valid_t = None
        self._active = False

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        """Open the port (non-blocking reads) and send the sensor settings."""
        import serial  # pyserial, imported here so the simulated bench does not need it

        try:
            self.port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0, write_timeout=0.1)
        except (serial.SerialException, ValueError) as exc:
            raise IgenError(f"bench.imu.url: cannot open {self.url!r}: {exc}") from None
        self.parser = proto.FrameParser()
        if self.send_config:
            try:
                self._send_config()
            except serial.SerialException as exc:
                self.cleanup()
                raise IgenError(f"bench.imu.url: cannot write to {self.url!r}: {exc}") from None

    def _send_config(self) -> None:
        cmds = [(proto.CMD_GYRO_RANGE, self.gyro_fs_sel), (proto.CMD_DLPF, self.dlpf_cfg),
                (proto.CMD_RATE_DIV, self.rate_div), (proto.CMD_ACCEL_ON, int(self.accel)),
                (proto.CMD_STREAM, 1)]
        self.port.write(b"".join(proto.encode_command(op, v) for op, v in cmds))

    def activate(self) -> None:
        """Wait (up to ``startup_timeout_s``: opening the port resets the Uno) for a valid frame with
        the requested gyro range, then start the staleness watchdog."""
        deadline = self.clock() + self.startup_timeout_s
        resend = self.clock() + 0.5
        while True:
            frames = self._poll()
            if frames and frames[-1].gyro_fs_sel == self.gyro_fs_sel:
                break
            now = self.clock()
            if now > deadline:
                got = (f"frames arrive with FS_SEL {frames[-1].gyro_fs_sel}, not {self.gyro_fs_sel}"
                       if frames else f"{self.parser.crc_errors} bad frames, "
                                      f"{self.parser.skipped_bytes} garbage bytes")
                raise ImuTimeout(f"IMU on {self.url}: no valid frame within {self.startup_timeout_s:g} s "
                                 f"of start-up ({got}); check the port, the baud rate and the firmware",
                                 url=self.url)
            if self.send_config and now > resend:
                self._send_config()
                resend = now + 0.5
            time.sleep(0.001)
        self._last_valid_t = self.clock()
        self._active = True

    def deactivate(self) -> None:
        """Stop streaming (best effort, never raises)."""
        self._active = False
        try:
            if self.port is not None and self.port.is_open:
                self.port.write(proto.encode_command(proto.CMD_STREAM, 0))
        except Exception as exc:  # noqa: BLE001 - a fault path: the port may be gone
            logger.warning("IMU on %s: stop-streaming command failed: %s: %s", self.url, type(exc).__name__, exc)

    def cleanup(self) -> None:
        port, self.port = self.port, None
        if port is not None:
            try:
                port.close()
            except Exception as exc:  # noqa: BLE001
                logger.warning("IMU on %s: closing the port failed: %s: %s", self.url, type(exc).__name__, exc)

    # ------------------------------------------------------------------ cyclic
    def _poll(self) -> list:
        try:
            data = self.port.read(self.port.in_waiting or 1)
        except Exception as exc:
            raise ImuTimeout(f"IMU on {self.url}: read failed: {exc}", url=self.url) from None
        return self.parser.feed(data) if data else []

    def read(self) -> ImuSample | None:
        """The newest valid frame since the last call, or None; raises on timeout, gap or CRC storm."""
        frames = self._poll()
        now = self.clock()
        for f in frames:
            if f.lost > self.max_gap:
                raise ImuSequenceGap(f"IMU: {f.lost} frames lost before frame {f.seq} "
                                     f"(at most {self.max_gap} allowed)", lost=f.lost, seq=f.seq)
        if self.parser.bad_in_a_row >= self.crc_storm:
            raise ImuCrcError(f"IMU: {self.parser.bad_in_a_row} bad-CRC frames in a row "
                              f"({self.parser.crc_errors} in total)", crc_errors=self.parser.crc_errors)
        if frames:
            self.last_frame = frames[-1]
            self._last_valid_t = now
            f = frames[-1]
            return ImuSample(seq=f.seq, t=now, gyro_rad_s=f.gyro_rad_s(), accel_m_s2=f.accel_m_s2())
        if self._active and now - self._last_valid_t > self.timeout_s:
            raise ImuTimeout(f"IMU: no valid frame for {1e3 * (now - self._last_valid_t):.1f} ms "
                             f"(timeout {1e3 * self.timeout_s:g} ms)", stale_s=now - self._last_valid_t)
        return None

    @property
    def stats(self) -> dict:
        """Line statistics for the summary: frames, CRC errors, garbage bytes, lost frames."""
        p = self.parser
        return {"frames": p.frames, "crc_errors": p.crc_errors, "skipped_bytes": p.skipped_bytes,
                "lost_frames": p.lost_frames, "gaps": p.gaps}

