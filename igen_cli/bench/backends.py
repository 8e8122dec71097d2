"""Backend selection for ``igen run``, in one place: the device file's ``bench:`` section or ``--bench``.

``bench:`` section (every key optional; validated with located errors)::

    bench:
      loop_rate_hz: 1000          # control loop rate
      sensing_delay_ms: 1.0       # IMU sample -> loop latency (sim bench: serial line + Arduino)
      calibration_s: 0.5          # gyro bias calibration at rest at start-up
      spinup_s: 0.5               # then the flywheels ramp to their speed
      omega_filter_hz: 50         # Omega / Omega_dot estimator cut-off (delay 2 zeta / w - dt / 2 = 4.0 ms)
      max_overruns_in_a_row: 10   # overrun storm threshold
      verdict: {in_band_error_pct: 10, full_band_error_pct: 25, in_band_hz: 5, window_s: 2}
      imu:    {backend: serial, url: /dev/ttyACM0, baud: 1000000}
      motors: {backend: epos4, interface: socketcan, channel: can0, node_ids: [1, 2, 3, 4]}
      ft:     {backend: netft, host: 192.168.1.1, port: 49152}

What the device's sensors and drive train really are (identified by ``igen validate --identify``;
the simulated bench's plant uses them when the file is ``igen run --plant``'s TRUE_DEVICE, and
``igen validate`` corrects a log with them when the file is the model)::

    bench:
      sensing_delay_ms: 3.0                 # the true IMU sample -> loop latency
      imu: {alignment_deg: [0.0, 2.0, 0.0]} # IMU axes = Exp(alignment) applied to frame axes (rotation vector)
      ft:  {offset_Nm: [1e-3, 0, 0], scale: 1.02}   # reading = scale * true torque + offset
      motors:
        friction:                           # joint torque lost to friction, per motor
          gimbal1: {coulomb_Nm: 0.003, viscous_Nm_s_per_rad: 2.0e-4}

Names: imu ``sim | serial``; motors ``sim | epos4``; ft ``sim | netft | none``.

Real backends live in modules imported lazily (so the sim bench needs neither pyserial nor
python-can): ``igen_cli.bench.imu_serial.SerialImu``, ``igen_cli.bench.epos4.Epos4Motors``,
``igen_cli.bench.netft.NetFt``. Each is constructed as ``Class(config, device)`` where ``config``
is the validated sub-section (a dict with every key below, defaults filled in, plus ``loop_rate_hz``
and ``sensing_delay_ms`` of the bench) and ``device`` the loaded :class:`~igen_cli.device.Device`
(for ``device.actuators``: ratios, torque constants, current limits). Backend-specific extra keys go
under ``options:`` (a free mapping) and are the backend's to validate.
"""

from __future__ import annotations

import importlib

from ..config.bench import (BENCH_SCHEMA, FT_BACKENDS, IMU_BACKENDS, LOOP_RATE_RANGE_HZ,  # noqa: F401 (re-exported)
                            MOTOR_BACKENDS, SENSING_DELAY_RANGE_MS, bench_config)
from ..errors import IgenError
from .interfaces import BenchFault

REAL = {
    ("imu", "serial"): ("igen_cli.bench.imu_serial", "SerialImu", "pyserial"),
    ("motors", "epos4"): ("igen_cli.bench.epos4", "Epos4Motors", "python-can, canopen"),
    ("ft", "netft"): ("igen_cli.bench.netft", "NetFt", ""),
}

def _real(part, name, config, device):
    module, cls, packages = REAL[(part, name)]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            raise IgenError(f"bench {part} backend {name!r} is not available: module {module} is missing "
                            "from this installation") from None
        raise IgenError(f"bench {part} backend {name!r} needs the package {exc.name!r}"
                        + (f" ({packages})" if packages else "") + "; install it to use real hardware") from None
    try:
        klass = getattr(mod, cls)
    except AttributeError:
        raise IgenError(f"bench {part} backend {name!r}: {module} has no class {cls}") from None
    try:
        return klass(config, device)
    except BenchFault:
        raise
    except IgenError as exc:   # a configuration the backend refuses: say where it is in the device file
        if getattr(device, "doc", None) is None:
            raise
        raise device.doc.error(("bench", part), str(exc)) from None


def make_backends(device, bench_option: str | None = None, sim_bench=None, config=None):
    """``(imu, motors, ft)`` backends for ``device`` (``ft`` is None for ``ft: {backend: none}``).

    The simulated parts share one plant: ``sim_bench`` (a :class:`~igen_cli.bench.simbench.SimBench`)
    must be given when any part is ``sim``. ``config`` is :func:`bench_config`'s result (computed here
    if omitted).
    """
    cfg = config or bench_config(device, bench_option)
    out = []
    for part in ("imu", "motors", "ft"):
        name = cfg[part]["backend"]
        sub = {**cfg[part], "loop_rate_hz": cfg["loop_rate_hz"], "sensing_delay_ms": cfg["sensing_delay_ms"]}
        if name == "none":
            out.append(None)
        elif name == "sim":
            if sim_bench is None:
                raise IgenError(f"bench {part} backend 'sim' needs a simulated bench")
            out.append(sim_bench.backend(part))
        else:
            out.append(_real(part, name, sub, device))
    return tuple(out)
