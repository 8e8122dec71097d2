"""Protocol tests of the real-hardware bench backends, with the real libraries and no hardware:

* IMU frames over pyserial's ``loop://`` through :class:`SerialImu`; the frame parser fuzzed with hypothesis.
* A simulated EPOS4 (CiA 402) node on python-can's virtual bus, built on canopen's LocalNode.
* An ATI Net F/T RDT server on UDP loopback plus an http.server serving netftapi2.xml.
"""

from __future__ import annotations

import http.server
import math
import socket
import struct
import threading
import time
import uuid

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from numpy.testing import assert_allclose

from igen_cli.bench import epos4, imu_protocol as proto, netft
from igen_cli.bench.imu_serial import SerialImu
from igen_cli.bench.interfaces import (DriveFault, FtTimeout, HeartbeatLost, ImuCrcError, ImuSequenceGap,
                                       ImuTimeout, MotorCommand)
from igen_cli.device import load_device
from igen_cli.errors import IgenError


def wait_until(predicate, timeout=10.0):
    """Poll ``predicate`` (bus threads deliver asynchronously); a timeout is a failure, not a measurement."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.002)
    raise AssertionError("condition not reached")


# =========================================================================== IMU protocol

def frames(seqs, fs_sel=1, accel=False):
    return [proto.encode_frame(s, 1000 * s, [s % 30000, -7, 32767], [0, 0, 8192] if accel else None,
                               gyro_fs_sel=fs_sel) for s in seqs]


def test_crc_check_value_and_frame_lengths():
    assert proto.crc16_ccitt(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value
    assert proto.crc16_ccitt_bitwise(b"123456789") == 0x29B1  # what the firmware's loop computes
    assert len(frames([0])[0]) == proto.GYRO_ONLY_LEN == 17
    assert len(frames([0], accel=True)[0]) == proto.WITH_ACCEL_LEN == 23


def test_parser_decodes_units_wraps_and_gaps():
    p = proto.FrameParser()
    data = b"".join(frames([65534, 65535], fs_sel=1, accel=True) + frames([1], fs_sel=3))
    out = p.feed(data)
    assert [f.seq for f in out] == [65534, 65535, 65537]  # unwrapped across the u16 wrap
    assert out[2].lost == 1 and p.lost_frames == 1 and p.gaps == 1
    assert_allclose(out[0].gyro_rad_s(), np.radians(np.array([65534 % 30000, -7, 32767]) / 65.5))
    assert_allclose(out[2].gyro_rad_s()[2], math.radians(32767 / 16.4))
    assert_allclose(out[0].accel_m_s2(), [0, 0, 9.80665 * 8192 / 16384])
    assert out[2].accel_m_s2() is None


def test_parser_counts_bad_crc_and_keeps_the_rest():
    good = frames(range(5))
    bad = bytearray(good[2])
    bad[10] ^= 0x40
    p = proto.FrameParser()
    out = p.feed(b"".join([good[0], good[1], bytes(bad), good[3], good[4]]))
    assert [f.seq for f in out] == [0, 1, 3, 4]
    assert p.crc_errors == 1 and out[2].lost == 1


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=64))
def test_crc_fast_path_equals_the_firmware_loop(data):
    assert proto.crc16_ccitt(data) == proto.crc16_ccitt_bitwise(data)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.lists(st.integers(1, 40), max_size=12))
def test_parser_never_crashes_on_random_bytes(data, cuts):
    p = proto.FrameParser()
    pos = 0
    for c in cuts:
        p.feed(data[pos:pos + c])
        pos += c
    p.feed(data[pos:])
    assert p.frames >= 0 and len(p._buf) < proto.MAX_FRAME_LEN + len(data)


def test_parser_false_sync_does_not_hold_back_a_valid_frame():
    # hypothesis' find: garbage ending in a sync word; the bogus header reads the real frame's
    # timestamp byte as cfg, claims 23 bytes and used to wait for more data
    f = frames([8389])[0]
    assert f[6] & 0x80  # the byte read as cfg claims the 23-byte length
    out = proto.FrameParser().feed(b"\xa5Z" + f)
    assert [fr.seq for fr in out] == [8389]


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=80), st.integers(0, 60000), st.integers(1, 6), st.booleans(),
       st.lists(st.integers(1, 30), max_size=10))
def test_parser_resynchronizes_after_garbage(garbage, seq0, n, accel, cuts):
    valid = frames(range(seq0, seq0 + n), accel=accel)
    stream = garbage + b"".join(valid)
    p = proto.FrameParser()
    out, pos = [], 0
    for c in cuts:
        out += p.feed(stream[pos:pos + c])
        pos += c
    out += p.feed(stream[pos:])
    decoded = [f for f in out if f.seq % 65536 in range(seq0, seq0 + n) and f.gyro_counts[1] == -7]
    assert [f.seq % 65536 for f in decoded] == list(range(seq0, seq0 + n))


# --------------------------------------------------------------------------- SerialImu over loop://

class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


IMU_CONFIG = {"backend": "serial", "url": "loop://", "baud": 1000000, "sample_rate_hz": 1000.0,
              "gyro_range_deg_s": 500, "dlpf_hz": 188.0, "timeout_ms": 20.0, "max_sequence_gap": 2,
              "crc_storm_frames": 4, "options": {"startup_timeout_s": 1.0}}


@pytest.fixture
def imu():
    clock = FakeClock()
    dev = SerialImu(IMU_CONFIG, None, clock=clock)
    dev.configure()
    yield dev, clock
    dev.deactivate()
    dev.cleanup()


def test_serial_imu_streams_over_loop(imu):
    dev, clock = imu
    dev.port.write(b"".join(frames([7, 8])))
    dev.activate()  # the echoed configuration commands are garbage to the parser: it resyncs
    assert dev.parser.skipped_bytes == 5 * 4 and dev.parser.frames == 2
    assert dev.read() is None  # nothing new
    dev.port.write(b"".join(frames([9, 10])))
    s = dev.read()
    assert s.seq == 10 and s.t == clock.t
    assert_allclose(s.gyro_rad_s, np.radians(np.array([10, -7, 32767]) / 65.5))
    clock.t += 0.015
    assert dev.read() is None  # 15 ms: still within the 20 ms timeout
    assert dev.stats["lost_frames"] == 0
    clock.t += 0.006
    with pytest.raises(ImuTimeout, match="no valid frame for 21"):
        dev.read()


def test_serial_imu_faults(imu):
    dev, clock = imu
    dev.port.write(frames([0])[0])
    dev.activate()
    dev.port.write(b"".join(frames([1, 4])))  # 2 lost: allowed
    assert dev.read().seq == 4
    dev.port.write(frames([8])[0])  # 3 lost: more than max_sequence_gap
    with pytest.raises(ImuSequenceGap) as gap:
        dev.read()
    assert gap.value.code == 12 and gap.value.details["lost"] == 3
    bad = [bytearray(f) for f in frames(range(9, 13))]
    for b in bad:
        b[-1] ^= 0xFF
    dev.port.write(b"".join(bytes(b) for b in bad))
    with pytest.raises(ImuCrcError):
        dev.read()


def test_serial_imu_activate_times_out_without_frames():
    dev = SerialImu({**IMU_CONFIG, "options": {"startup_timeout_s": 0.05}}, None)
    dev.configure()
    try:
        with pytest.raises(ImuTimeout, match="no valid frame"):
            dev.activate()
    finally:
        dev.cleanup()


def test_serial_imu_refuses_a_rate_the_line_cannot_carry():
    with pytest.raises(IgenError, match="at most 677 frames/s"):
        SerialImu({**IMU_CONFIG, "baud": 115200}, None)
    SerialImu({**IMU_CONFIG, "baud": 115200, "sample_rate_hz": 500.0}, None)  # 74 % of the line
    with pytest.raises(IgenError, match="1000/\\(1\\+div\\)"):
        SerialImu({**IMU_CONFIG, "sample_rate_hz": 300.0}, None)


# =========================================================================== EPOS4 on a virtual CAN bus

class SimEpos4:
    """A CiA 402 drive on canopen's LocalNode: SDO server, NMT, heartbeat (from 0x1017 writes), PDOs
    honouring the mapping the host wrote, a state machine driven by the controlword, a perfect CSP
    tracker, an EMCY producer."""

    SW = {"SWITCH ON DISABLED": 0x0240, "READY TO SWITCH ON": 0x0221, "SWITCHED ON": 0x0223,
          "OPERATION ENABLED": 0x0237, "QUICK STOP ACTIVE": 0x0217, "FAULT": 0x0208}

    def __init__(self, network, node_id, rated_mA, start_counts=12345):
        import canopen

        self.node = canopen.LocalNode(node_id, epos4.epos4_object_dictionary())
        self.id = node_id
        network.add_node(self.node)
        self.network = network
        self.state = "SWITCH ON DISABLED"
        self.position = start_counts
        self.velocity = 0
        self.torque_pm = 0
        self.target_torque = 0
        self.cw_log = []
        self.rpdo_log = []
        self.sync_count = 0
        self.error_code = 0
        self._pending = None
        self.node.data_store.setdefault(0x6075, {})[0] = struct.pack("<I", rated_mA)
        self.node.data_store.setdefault(0x60A9, {})[0] = struct.pack("<I", 0xFDB44700)  # 0.001 rpm
        self.node.add_read_callback(self.on_read)
        self.node.add_write_callback(self.on_write)
        network.subscribe(0x80, self.on_sync)
        network.subscribe(0x200 + node_id, self.on_rpdo)

    def get(self, index, sub, fmt):
        data = self.node.data_store.get(index, {}).get(sub)
        if data is None:
            data = self.node.object_dictionary[index][sub].encode_raw(
                self.node.object_dictionary[index][sub].default) if sub else b"\0\0\0\0"
        return struct.unpack(fmt, data)[0]

    def statusword(self):
        return self.SW[self.state]

    def values(self):
        return {0x6041: self.statusword(), 0x6064: self.position, 0x606C: self.velocity,
                0x6077: self.torque_pm, 0x603F: self.error_code}

    def on_read(self, index, subindex, od):
        return self.values().get(index)

    def on_write(self, index, subindex, od, data):
        if index == 0x6040:
            self.controlword(struct.unpack("<H", data)[0])

    def controlword(self, cw):
        self.cw_log.append(cw)
        s = self.state
        if s == "FAULT":
            if cw & 0x80 and not (self.cw_log[-2:-1] and self.cw_log[-2] & 0x80):
                self.state, self.error_code = "SWITCH ON DISABLED", 0
            return
        if cw & 0x02 == 0:
            self.state = "SWITCH ON DISABLED"  # disable voltage
        elif cw & 0x04 == 0:
            self.state = "QUICK STOP ACTIVE" if s == "OPERATION ENABLED" else "SWITCH ON DISABLED"
        elif cw & 0x8F == 0x06:
            self.state = "READY TO SWITCH ON"
        elif cw & 0x8F == 0x07 and s in ("READY TO SWITCH ON", "OPERATION ENABLED"):
            self.state = "SWITCHED ON"
        elif cw & 0x8F == 0x0F and s in ("SWITCHED ON", "OPERATION ENABLED"):
            self.state = "OPERATION ENABLED"

    def mapping(self, base, k):
        count = self.get(base + k, 0, "<B") if 0 in self.node.data_store.get(base + k, {}) else 0
        return [self.get(base + k, s, "<I") for s in range(1, count + 1)]

    def on_rpdo(self, can_id, data, timestamp):
        self._pending = bytes(data)

    def apply_rpdo(self, data):
        off, fields = 0, {}
        for entry in self.mapping(0x1600, 0):
            index, bits = entry >> 16, entry & 0xFF
            fmt = {16: "<h", 32: "<i"}[bits] if index != 0x6040 else "<H"
            fields[index] = struct.unpack_from(fmt, data, off)[0]
            off += bits // 8
        self.rpdo_log.append(fields)
        self.controlword(fields[0x6040])
        if self.state == "OPERATION ENABLED":
            mode = self.get(0x6060, 0, "<b")
            if mode == 8:
                self.velocity = (fields[0x607A] - self.position) * 1000  # counts per period, arbitrary
                self.position = fields[0x607A]
                self.torque_pm = fields.get(0x60B2, 0)
            else:
                self.target_torque = fields[0x6071]
                self.torque_pm = fields[0x6071]

    def on_sync(self, can_id, data, timestamp):
        if self.node.nmt.state != "OPERATIONAL":
            return
        self.sync_count += 1
        if self._pending is not None:
            data, self._pending = self._pending, None
            self.apply_rpdo(data)
        vals = self.values()
        for k in range(4):
            cob = self.get(0x1800 + k, 1, "<I")
            every = self.get(0x1800 + k, 2, "<B")
            if cob & 0x80000000 or not 1 <= every <= 240 or self.sync_count % every:
                continue
            payload = b""
            for entry in self.mapping(0x1A00, k):
                index, bits = entry >> 16, entry & 0xFF
                payload += struct.pack({16: "<H" if index == 0x6041 else "<h", 32: "<i"}[bits], vals[index])
            self.network.send_message(cob & 0x7FF, payload)

    def fault(self, code=0x2310):
        self.state, self.error_code = "FAULT", code
        self.node.emcy.send(code, 0x01)


@pytest.fixture
def can_bench():
    import can
    import canopen

    channel = f"igen-test-{uuid.uuid4().hex[:8]}"
    dev = load_device("prototype")
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    net.connect()
    rated = [round(dev.actuators[m].motor["nominal_current_A"] * 1000) for m in dev.motors]
    sims = [SimEpos4(net, nid, r) for nid, r in zip((1, 2, 3, 4), rated)]
    config = {"backend": "epos4", "interface": "virtual", "channel": channel, "bitrate": 1000000,
              "node_ids": [1, 2, 3, 4], "mode": "cst", "heartbeat_ms": 40.0, "encoder_counts_per_rev": 2048,
              "loop_rate_hz": 100.0, "sensing_delay_ms": 1.0,
              "options": {"mode": {"gimbal1": "csp", "gimbal2": "csp"}, "counts_per_rev": {"flywheel1": 48,
                                                                                          "flywheel2": 48}}}
    motors = epos4.Epos4Motors(config, dev)
    yield motors, sims, dev
    motors.deactivate()
    motors.cleanup()
    for s in sims:
        s.node.nmt.stop_heartbeat()
    net.disconnect()


def test_cia402_statusword_decoding():
    assert epos4.cia402_state(0x0240) == "SWITCH ON DISABLED"
    assert epos4.cia402_state(0x0221) == "READY TO SWITCH ON"
    assert epos4.cia402_state(0x0233) == "SWITCHED ON"
    assert epos4.cia402_state(0x0637) == "OPERATION ENABLED"
    assert epos4.cia402_state(0x0217) == "QUICK STOP ACTIVE"
    assert epos4.cia402_state(0x0208) == "FAULT"
    assert epos4.velocity_unit_rpm(0xFDB44700) == pytest.approx(1e-3)


def test_cia402_table_is_canopens():
    """The statusword decoding and the enable path come from canopen's CiA 402 profile: every
    16-bit statusword decodes as BaseNode402.state would, and each state's next controlword is the
    transition table's step towards OPERATION ENABLED."""
    from canopen.profiles.p402 import State402

    def canopen_state(sw):
        return next((n for n, (m, v) in State402.SW_MASK.items() if sw & m == v), None)

    for sw in range(1 << 16):
        ours = epos4.cia402_state(sw)
        assert ours == (canopen_state(sw) or f"UNKNOWN (0x{sw:04X})")
    steps = {"SWITCH ON DISABLED": 0x06, "READY TO SWITCH ON": 0x07, "SWITCHED ON": 0x0F,
             "QUICK STOP ACTIVE": 0x00, "FAULT": 0x80, "OPERATION ENABLED": None,
             "NOT READY TO SWITCH ON": None, "FAULT REACTION ACTIVE": None}
    assert {st: epos4.next_controlword(st) for st in steps} == steps
    # walking the table from power-on reaches OPERATION ENABLED in three steps (transitions 2, 3, 4)
    state, path = "SWITCH ON DISABLED", []
    while (cw := epos4.next_controlword(state)) is not None:
        path.append(cw)
        state = State402.next_state_indirect(state)
    assert path == [0x06, 0x07, 0x0F] and state == "OPERATION ENABLED"
    assert (epos4.MODE_CSP, epos4.MODE_CST) == (8, 10)


def test_epos4_state_machine_csp_and_cst_targets(can_bench):
    import canopen

    motors, sims, dev = can_bench
    motors.configure()
    assert all(isinstance(n, canopen.BaseNode402) for n in motors.nodes)
    assert [s.get(0x6060, 0, "<b") for s in sims] == [8, 8, 10, 10]
    assert sims[0].get(0x60C2, 1, "<B") == 10  # 100 Hz loop -> 10 ms interpolation period
    assert sims[0].get(0x1016, 1, "<I") == (127 << 16) | 40  # the drive watches the host's heartbeat
    assert sims[2].mapping(0x1600, 0) == [0x60400010, 0x60710010]
    motors.activate()
    assert all(s.state == "OPERATION ENABLED" for s in sims)
    assert sims[0].cw_log[:3] == [0x06, 0x07, 0x0F]  # Shutdown -> Switch on -> Enable operation
    a0, a2 = motors.axes[0], motors.axes[2]
    q = np.array([0.1, -0.2, 0.0, 0.0])
    tau = np.array([0.0, 0.0, 0.02, -0.02])
    for _ in range(40):
        motors.write(MotorCommand(position_rad=q, torque_Nm=tau))
        time.sleep(0.005)
        if sims[0].position != 12345 and sims[2].torque_pm:
            break
    expected = 12345 + round(0.1 * 2048 * a0.ratio / (2 * math.pi))
    wait_until(lambda: sims[0].position == expected)
    pm = round(1000 * 0.02 / a2.rated_torque_Nm)  # direct drive: ratio 1, efficiency 1
    wait_until(lambda: sims[2].target_torque == pm and sims[3].target_torque == -pm)
    state = wait_until(lambda: (lambda s: s if abs(s.position_rad[0] - 0.1) < 1e-3 else None)(motors.read()))
    assert_allclose(state.position_rad[:2], q[:2], atol=2 * math.pi / (2048 * a0.ratio))
    assert_allclose(state.current_A[2], pm / 1000 * a2.rated_current_A, rtol=1e-9)
    assert state.faults == ()
    motors.deactivate()
    wait_until(lambda: all(s.state in ("QUICK STOP ACTIVE", "SWITCH ON DISABLED") for s in sims))
    motors.deactivate()  # idempotent


def test_epos4_activation_resets_a_fault_and_reports_a_stuck_drive(can_bench):
    """A drive found in FAULT is reset (0x80) and enabled through canopen's table; one that stays in
    FAULT is a DriveFault naming the state and the error code within enable_timeout_s, with a
    falling edge (0x00) between two resets (the reset acts on a rising edge of bit 7)."""
    motors, sims, _ = can_bench
    sims[0].state, sims[0].error_code = "FAULT", 0x2310
    stuck = sims[1]
    stuck.state, stuck.error_code = "FAULT", 0x7320
    stuck.controlword = lambda cw: stuck.cw_log.append(cw)      # this one never leaves FAULT
    motors.opts["enable_timeout_s"] = 0.3
    motors.configure()
    with pytest.raises(DriveFault, match=r"node 2 \(gimbal2\) did not reach OPERATION ENABLED within 0.3 s: "
                                         r"stuck in FAULT") as exc:
        motors.activate()
    assert exc.value.code == 14 and "error code 0x7320" in str(exc.value)
    assert sims[0].state == "OPERATION ENABLED" and sims[0].cw_log[:4] == [0x80, 0x06, 0x07, 0x0F]
    assert stuck.cw_log[:3] == [0x80, 0x00, 0x80]


def test_epos4_fault_and_emcy_raise_drive_fault(can_bench):
    motors, sims, _ = can_bench
    motors.configure()
    motors.activate()
    motors.read()
    sims[1].fault(0x2310)
    with pytest.raises(DriveFault, match="gimbal2") as exc:
        wait_until(lambda: motors.read() and False, timeout=2.0)
    assert exc.value.code == 14 and "0x2310" in str(exc.value)


def test_epos4_heartbeat_stop_raises_heartbeat_lost(can_bench):
    motors, sims, _ = can_bench
    motors.configure()
    motors.activate()
    motors.read()
    sims[3].node.nmt.stop_heartbeat()
    with pytest.raises(HeartbeatLost, match="node 4"):
        wait_until(lambda: motors.read() and False, timeout=2.0)


def test_epos4_refuses_a_bus_it_would_overload():
    dev = load_device("prototype")
    config = {"node_ids": [1, 2, 3, 4], "mode": "csp", "loop_rate_hz": 1000.0, "bitrate": 1000000,
              "heartbeat_ms": 50.0, "encoder_counts_per_rev": 2048}
    with pytest.raises(IgenError, match="split the drives over two buses"):
        epos4.Epos4Motors(config, dev)
    m = epos4.Epos4Motors({**config, "mode": "cst"}, dev)  # fits with velocity every few SYNCs
    assert m.feedback_every > 1 and m.bus_load <= 1.0
    with pytest.raises(IgenError, match="one CANopen node id per motor"):
        epos4.Epos4Motors({**config, "node_ids": [1, 2]}, dev)


# =========================================================================== Net F/T on UDP loopback

NETFT_XML = """<?xml version="1.0"?>
<netft><setserial>FT12345</setserial><cfgcpf>1000000</cfgcpf><cfgcpt>1000</cfgcpt>
<cfgfu>2</cfgfu><cfgtu>4</cfgtu><scfgfu>N</scfgfu><scfgtu>N-mm</scfgtu><comrdtrate>500</comrdtrate></netft>"""


class NetFtServer:
    """RDT over UDP: answers 'start real-time streaming' with a record every 2 ms until 'stop'."""

    COUNTS = (1500000, -250000, 9810000, 250000, -125000, 4000)  # 1.5 N, ..., 250 N mm, ...

    def __init__(self):
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.settimeout(0.002)
        self.port = self.udp.getsockname()[1]
        self.commands = []
        self.client = None
        self.paused = False
        self.running = True
        self.seq = 0
        xml = NETFT_XML.encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                if self.path != "/netftapi2.xml":
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", "text/xml")
                self.send_header("Content-Length", str(len(xml)))
                self.end_headers()
                self.wfile.write(xml)

            def log_message(self, *args):
                pass

        self.http = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.http_port = self.http.server_address[1]
        self.threads = [threading.Thread(target=self.http.serve_forever, daemon=True),
                        threading.Thread(target=self.serve_udp, daemon=True)]
        for t in self.threads:
            t.start()

    def serve_udp(self):
        while self.running:
            try:
                data, addr = self.udp.recvfrom(64)
                header, cmd, count = netft.REQUEST.unpack(data)
                assert header == 0x1234
                self.commands.append(cmd)
                self.client = addr if cmd == netft.CMD_START_REALTIME else None
            except (socket.timeout, OSError):
                pass
            if self.client and not self.paused:
                self.seq += 1
                self.udp.sendto(netft.encode_record(self.seq, self.seq * 4, 0, self.COUNTS), self.client)

    def close(self):
        self.running = False
        self.http.shutdown()
        self.http.server_close()
        for t in self.threads:
            t.join(1.0)
        self.udp.close()


@pytest.fixture
def ft_server():
    server = NetFtServer()
    yield server
    server.close()


def test_netft_decodes_with_the_served_calibration(ft_server):
    ft = netft.NetFt({"host": "127.0.0.1", "port": ft_server.port, "timeout_ms": 50.0,
                      "options": {"http_port": ft_server.http_port}}, None)
    ft.configure()
    assert ft.calibration["counts_per_N"] == 1e6 and ft.calibration["counts_per_Nm"] == 1e6  # 1000 per N mm
    ft.activate()
    sample = wait_until(ft.read)
    assert_allclose(sample.force_N, [1.5, -0.25, 9.81])
    assert_allclose(sample.torque_Nm, [0.25, -0.125, 0.004])
    assert sample.seq >= 1 and netft.CMD_START_REALTIME in ft_server.commands
    ft_server.paused = True
    with pytest.raises(FtTimeout, match="no record"):
        wait_until(lambda: ft.read() and False, timeout=2.0)
    ft.deactivate()
    wait_until(lambda: ft_server.commands[-1] == netft.CMD_STOP)
    ft.deactivate()  # idempotent
    ft.cleanup()
    ft.cleanup()


def test_netft_calibration_parsing():
    cal = netft.parse_calibration("<netft><cfgcpf>4448.2216152605</cfgcpf><cfgcpt>1000</cfgcpt>"
                                  "<scfgfu>lbf</scfgfu><scfgtu>lbf-in</scfgtu></netft>")
    assert cal["counts_per_N"] == pytest.approx(1000.0)  # 4448 counts/lbf = 1000 counts/N
    assert cal["counts_per_Nm"] == pytest.approx(1000 / 0.1129848290276167)
    with pytest.raises(ValueError, match="cfgcpt"):
        netft.parse_calibration("<netft><cfgcpf>1</cfgcpf></netft>")


def test_netft_unreachable_config_is_an_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    ft = netft.NetFt({"host": "127.0.0.1", "port": 49152, "options": {"http_port": free, "http_timeout_s": 0.5}},
                     None)
    with pytest.raises(IgenError, match="cannot read the Net F/T configuration"):
        ft.configure()


def test_epos4_silent_bus_is_a_clear_error_and_safe_to_unwind():
    dev = load_device("prototype")
    config = {"interface": "virtual", "channel": f"igen-empty-{uuid.uuid4().hex[:8]}", "node_ids": [1, 2, 3, 4],
              "mode": "cst", "loop_rate_hz": 100.0, "heartbeat_ms": 40.0, "encoder_counts_per_rev": 2048,
              "options": {"sdo_timeout_s": 0.05}}
    motors = epos4.Epos4Motors(config, dev)
    with pytest.raises(IgenError, match="node 1 \\(gimbal1\\) does not answer"):
        motors.configure()
    motors.deactivate()  # the fault path after a partial configure never raises
    motors.cleanup()
    motors.cleanup()


def test_missing_ports_are_clear_errors():
    imu = SerialImu({**IMU_CONFIG, "url": "/dev/igen-no-such-port"}, None)
    with pytest.raises(IgenError, match="cannot open '/dev/igen-no-such-port'"):
        imu.configure()
    imu.deactivate()
    imu.cleanup()
    with pytest.raises(IgenError, match="unknown keys \\['acel'\\]"):
        SerialImu({**IMU_CONFIG, "options": {"acel": True}}, None)
