"""Slow, obvious references for simulated motion, shared by the tests in tests/sim.

The truth is integrated independently of how it was built: the attitude from the body rates by
classic RK4 on q' = q (0, omega) / 2, the position from the NED acceleration by Simpson's rule
per step (exact for a quadratic acceleration). A scenario's truth is self-consistent when these
reproduce its quaternion and position.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from bridge import quaternion as qm
from bridge.sim.motion import TruthState

TruthAt = Callable[[float], TruthState]


def integrate(
    truth: TruthAt,
    t0: float,
    t1: float,
    rate_hz: float,
    before_step: Callable[[float], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(quaternion, position, velocity) at t1 integrated from the truth at t0.
    ``before_step(t)`` runs before each step (to change a plan at a given time)."""
    steps = max(1, round((t1 - t0) * rate_hz))
    h = (t1 - t0) / steps  # ends exactly at t1
    start = truth(t0)
    q = start.quaternion.copy()
    p = start.position_m.copy()
    v = start.velocity_mps.copy()

    def deriv(q: np.ndarray, w: np.ndarray) -> np.ndarray:
        return 0.5 * np.array(qm.multiply(q, (0.0, w[0], w[1], w[2])))

    for i in range(steps):
        t = t0 + i * h
        if before_step is not None:
            before_step(t)
        s0, sm, s1 = truth(t), truth(t + 0.5 * h), truth(t + h)
        w0, wm, w1 = s0.angular_velocity_rads, sm.angular_velocity_rads, s1.angular_velocity_rads
        k1 = deriv(q, w0)
        k2 = deriv(q + 0.5 * h * k1, wm)
        k3 = deriv(q + 0.5 * h * k2, wm)
        k4 = deriv(q + h * k3, w1)
        q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        q /= np.linalg.norm(q)
        a0, am, a1 = s0.acceleration_mps2, sm.acceleration_mps2, s1.acceleration_mps2
        p = p + h * v + h * h / 6.0 * (a0 + 2.0 * am)
        v = v + h / 6.0 * (a0 + 4.0 * am + a1)
    return q, p, v


def sample(truth: TruthAt, t0: float, t1: float, step_s: float) -> list[TruthState]:
    """The truth at t0, t0 + step, ... up to t1."""
    return [truth(t0 + i * step_s) for i in range(round((t1 - t0) / step_s) + 1)]


def body_direction(states: list[TruthState], ned: np.ndarray) -> np.ndarray:
    """A fixed earth-frame direction (e.g. the magnetic field) as the body sees it, per state."""
    return np.array([qm.rotate_inverse(s.quaternion, ned) for s in states])
