"""The hand that holds the device, as the loops are designed for it and the simulated bench models it.

A gripping hand is a spring-damper between the frame and the arm: with the device's own inertia it
rings at about 15 Hz, well damped. Motor torque on the frame reaches the hand through it,

    T_hand(s) = (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2),   w = 2 pi HAND_FREQUENCY_HZ,

so what a loop adds near the loop rate (encoder quantization through its derivative term, say) is
felt attenuated, roughly as 1/f above the hand's frequency. The loop design
(:func:`igen_cli.control.loop_design.encoder_noise_torque`) weighs the torque noise with it; the
simulated bench (:mod:`igen_cli.bench.simbench`) builds its hand from the same two numbers.
"""

from __future__ import annotations

import numpy as np

HAND_FREQUENCY_HZ = 15.0
"""Natural frequency of the hand holding the device (with the device's own inertia)."""
HAND_DAMPING = 0.7
"""Damping ratio of that hand."""


def transmission(f_hz, frequency_hz=HAND_FREQUENCY_HZ, damping=HAND_DAMPING) -> np.ndarray:
    """``|T_hand(j 2 pi f)|``: the fraction of a torque on the frame at ``f_hz`` the hand feels."""
    s = 2j * np.pi * np.asarray(f_hz, float)
    w = 2 * np.pi * frequency_hz
    return np.abs((2 * damping * w * s + w * w) / (s * s + 2 * damping * w * s + w * w))
