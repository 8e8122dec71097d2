"""A do-nothing bench for measuring and testing the loop alone."""

from __future__ import annotations

import numpy as np

from igen_cli.bench.interfaces import MotorState


class NullBench:
    """Backends and a controller that do nothing: what ``run_loop`` costs by itself (pacing, watchdog,
    bookkeeping). One object plays the IMU, the motors and the controller."""

    def __init__(self):
        self.state = MotorState(t=0.0, position_rad=np.zeros(1), velocity_rad_s=np.zeros(1), current_A=np.zeros(1))
        self.row = np.zeros(2)

    def configure(self):
        pass

    activate = deactivate = cleanup = configure

    def read(self):
        return self.state

    def write(self, cmd):
        pass

    def start(self, state):
        pass

    def update(self, t, imu, state, ft):
        return None, self.row
