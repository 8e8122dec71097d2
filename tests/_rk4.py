"""A textbook RK4 step of eq. (8) plus the washout, from the interpreted pieces: the oracle of the
bench's compiled reference step (igen_cli.control.reference)."""

import numpy as np


def textbook_rk4(r, wo, ref, om, dom, t, dt):
    def acc(q, v, s):
        return np.asarray(r.render_one(q, om + s * dom, v, dom)[0]) + wo.restoring(q, v, t + s)
    q0, v0 = ref
    k1q, k1v = v0, acc(q0, v0, 0.0)
    k2q, k2v = v0 + dt / 2 * k1v, acc(q0 + dt / 2 * k1q, v0 + dt / 2 * k1v, dt / 2)
    k3q, k3v = v0 + dt / 2 * k2v, acc(q0 + dt / 2 * k2q, v0 + dt / 2 * k2v, dt / 2)
    k4q, k4v = v0 + dt * k3v, acc(q0 + dt * k3q, v0 + dt * k3v, dt)
    return (np.array([q0 + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q), v0 + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)]),
            (k1v + 2 * k2v + 2 * k3v + k4v) / 6)
