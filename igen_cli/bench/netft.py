"""Force/torque backend: ATI Net F/T (the paper's Mini40 sensors, section IV-C) over UDP RDT.

The bench compares the torque the user applies to the handles with the model's eq. (5). A Net F/T
box serves the Raw Data Transfer protocol on UDP port 49152:

* request (8 bytes, big-endian): ``uint16 header = 0x1234, uint16 command, uint32 sample_count``;
  command 2 starts high-speed real-time streaming (sample_count 0 = forever), 0 stops it,
  0x42 sets the software bias.
* record (36 bytes, big-endian): ``uint32 rdt_sequence, uint32 ft_sequence, uint32 status,
  int32 Fx, Fy, Fz, Tx, Ty, Tz`` in counts.

The counts per force and per torque unit (``cfgcpf``, ``cfgcpt``) and the units themselves
(``cfgfu``/``cfgtu`` codes, or ``scfgfu``/``scfgtu`` names) are READ from the sensor's
``http://HOST/netftapi2.xml`` at configure time, never hard-coded, and converted to SI.

Config (the validated ``bench.ft`` section): ``host``, ``port``, ``timeout_ms``, ``options``
(``http_port`` 80, ``xml_url`` to override the whole URL, ``bias_on_activate`` false,
``fail_on_status`` true, ``http_timeout_s`` 2.0).
"""

from __future__ import annotations

import socket
import struct
import time
import urllib.error
import urllib.request
import xml.etree.ElementTree as ET

import defusedxml.ElementTree as SafeET
import numpy as np
from defusedxml import DefusedXmlException

from ..errors import IgenError, IgenValueError
from .interfaces import ForceTorqueBackend, FtSample, FtStatusError, FtTimeout

RDT_HEADER = 0x1234
CMD_STOP, CMD_START_REALTIME, CMD_BIAS = 0x0000, 0x0002, 0x0042
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")

FORCE_UNIT_N = {1: 4.4482216152605, 2: 1.0, 3: 4448.2216152605, 4: 1000.0, 5: 9.80665, 6: 9.80665e-3}
"""Net F/T force unit codes (cfgfu): lbf, N, klbf, kN, kgf, gf -> newtons per unit."""
TORQUE_UNIT_NM = {1: 0.1129848290276167, 2: 1.3558179483314004, 3: 1.0, 4: 1e-3, 5: 0.0980665, 6: 1000.0}
"""Net F/T torque unit codes (cfgtu): lbf-in, lbf-ft, N-m, N-mm, kgf-cm, kN-m -> N m per unit."""
FORCE_UNIT_NAMES = {"lbf": 1, "n": 2, "klbf": 3, "kn": 4, "kgf": 5, "gf": 6}
TORQUE_UNIT_NAMES = {"lbf-in": 1, "lbfin": 1, "lbf-ft": 2, "lbfft": 2, "n-m": 3, "nm": 3, "n-mm": 4,
                     "nmm": 4, "kgf-cm": 5, "kgfcm": 5, "kn-m": 6, "knm": 6}

XML_MAX_BYTES = 1_000_000
"""netftapi2.xml is a few kB; read no more than this."""

DEFAULT_OPTIONS = {"http_port": 80, "xml_url": None, "bias_on_activate": False, "fail_on_status": True,
                   "http_timeout_s": 2.0}


def encode_request(command: int, sample_count: int = 0) -> bytes:
    return REQUEST.pack(RDT_HEADER, command, sample_count)


def encode_record(rdt_sequence: int, ft_sequence: int, status: int, counts) -> bytes:
    """One RDT record (for tests and simulators)."""
    return RECORD.pack(rdt_sequence & 0xFFFFFFFF, ft_sequence & 0xFFFFFFFF, status, *(int(c) for c in counts))


def parse_calibration(xml_text: bytes | str) -> dict:
    """``{"counts_per_N", "counts_per_Nm", "force_unit", "torque_unit", "rdt_rate_hz"}`` from netftapi2.xml.

    ``cfgcpf`` counts per force unit, ``cfgcpt`` counts per torque unit; the unit is the code
    ``cfgfu``/``cfgtu`` or the name ``scfgfu``/``scfgtu``. Raises ValueError naming what is missing.
    """
    root = SafeET.fromstring(xml_text)   # defusedxml: no entity expansion, no external entities
    values = {}
    for elem in root.iter():
        tag = elem.tag.rsplit("}", 1)[-1].lower()
        if elem.text is not None:
            values.setdefault(tag, elem.text.strip())
    missing = [k for k in ("cfgcpf", "cfgcpt") if k not in values]
    if missing:
        raise IgenValueError(f"netftapi2.xml has no {' or '.join(missing)} (counts per force/torque)")
    cpf, cpt = float(values["cfgcpf"]), float(values["cfgcpt"])
    if cpf <= 0 or cpt <= 0:
        raise IgenValueError(f"netftapi2.xml: counts per force/torque must be positive, got {cpf:g}, {cpt:g}")

    def unit(code_key, name_key, names, table, what):
        if code_key in values:
            code = int(values[code_key])
        elif name_key in values:
            code = names.get(values[name_key].lower().replace(" ", "").replace("·", "-"), -1)
        else:
            raise IgenValueError(f"netftapi2.xml names no {what} unit ({code_key} or {name_key})")
        if code not in table:
            raise IgenValueError(f"netftapi2.xml: unknown {what} unit {values.get(code_key, values.get(name_key))!r}")
        return code

    fu = unit("cfgfu", "scfgfu", FORCE_UNIT_NAMES, FORCE_UNIT_N, "force")
    tu = unit("cfgtu", "scfgtu", TORQUE_UNIT_NAMES, TORQUE_UNIT_NM, "torque")
    rate = values.get("comrdtrate")
    return {"counts_per_N": cpf / FORCE_UNIT_N[fu], "counts_per_Nm": cpt / TORQUE_UNIT_NM[tu],
            "force_unit": fu, "torque_unit": tu, "rdt_rate_hz": float(rate) if rate else None}


class NetFt(ForceTorqueBackend):
    """One ATI Net F/T sensor. Samples are in the sensor frame (SI); ``t`` is the reception time
    on ``clock`` (default :func:`time.monotonic`), ``seq`` the RDT sequence number."""

    name = "netft"

    def __init__(self, config: dict, device=None, *, clock=time.monotonic):
        opts = {**DEFAULT_OPTIONS, **(config.get("options") or {})}
        unknown = set(opts) - set(DEFAULT_OPTIONS)
        if unknown:
            raise IgenValueError(f"bench.ft.options: unknown keys {sorted(unknown)}; valid are {sorted(DEFAULT_OPTIONS)}")
        if not config.get("host"):
            raise IgenError("bench.ft.host: the netft backend needs the sensor's address, e.g. 192.168.1.1")
        self.host = config["host"]
        self.port = int(config.get("port", 49152))
        self.timeout_s = float(config.get("timeout_ms", 50.0)) * 1e-3
        self.xml_url = opts["xml_url"] or f"http://{self.host}:{int(opts['http_port'])}/netftapi2.xml"
        self.http_timeout_s = float(opts["http_timeout_s"])
        self.bias_on_activate = bool(opts["bias_on_activate"])
        self.fail_on_status = bool(opts["fail_on_status"])
        self.clock = clock
        self.calibration: dict | None = None
        self.sock: socket.socket | None = None
        self.records = 0
        self.status_errors = 0
        self.last_status = 0
        self._last_t = None
        self._streaming = False

    def configure(self) -> None:
        """Read the calibration (counts per unit) from netftapi2.xml and open the UDP socket."""
        try:
            with urllib.request.urlopen(self.xml_url, timeout=self.http_timeout_s) as resp:
                text = resp.read(XML_MAX_BYTES + 1)
            if len(text) > XML_MAX_BYTES:
                raise IgenError(f"bench.ft: {self.xml_url} is larger than {XML_MAX_BYTES} bytes: not a netftapi2.xml")
        except (urllib.error.URLError, OSError) as exc:
            raise IgenError(f"bench.ft: cannot read the Net F/T configuration {self.xml_url}: {exc}") from None
        try:
            self.calibration = parse_calibration(text)
        except (ValueError, ET.ParseError, DefusedXmlException) as exc:
            raise IgenValueError(f"bench.ft: {self.xml_url}: {exc}") from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.connect((self.host, self.port))  # also filters datagrams from other senders

    def activate(self) -> None:
        """(Optionally bias, then) start high-speed real-time streaming; arm the staleness watchdog."""
        if self.bias_on_activate:
            self.sock.send(encode_request(CMD_BIAS))
        self.sock.send(encode_request(CMD_START_REALTIME, 0))
        self._streaming = True
        self._last_t = self.clock()

    def deactivate(self) -> None:
        """Send the stop command (best effort, never raises)."""
        if self._streaming and self.sock is not None:
            try:
                self.sock.send(encode_request(CMD_STOP))
            except OSError:
                pass
        self._streaming = False

    def cleanup(self) -> None:
        sock, self.sock = self.sock, None
        if sock is not None:
            sock.close()

    def read(self) -> FtSample | None:
        """Drain the socket; return the newest record in SI, None if none arrived this tick."""
        newest = None
        while True:
            try:
                data = self.sock.recv(512)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ICMP port unreachable: nobody at host:port
                raise FtTimeout(f"Net F/T {self.host}:{self.port}: {exc}", host=self.host) from None
            if len(data) >= RECORD.size:
                newest = data[-RECORD.size:] if len(data) % RECORD.size == 0 else data[:RECORD.size]
        now = self.clock()
        if newest is None:
            if self._streaming and now - self._last_t > self.timeout_s:
                raise FtTimeout(f"Net F/T {self.host}:{self.port}: no record for "
                                f"{1e3 * (now - self._last_t):.1f} ms (timeout {1e3 * self.timeout_s:g} ms)",
                                host=self.host, stale_s=now - self._last_t)
            return None
        rdt_seq, _ft_seq, status, *counts = RECORD.unpack(newest)
        self.records += 1
        self._last_t = now
        self.last_status = status
        if status:
            self.status_errors += 1
            if self.fail_on_status:
                raise FtStatusError(f"Net F/T {self.host}: status 0x{status:08X} (see the sensor's manual)",
                                    status=status)
        c = np.array(counts, float)
        return FtSample(t=now, force_N=c[:3] / self.calibration["counts_per_N"],
                        torque_Nm=c[3:] / self.calibration["counts_per_Nm"], seq=rdt_seq)
