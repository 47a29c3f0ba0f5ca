"""External force estimation from the measured momentum (paper §3.1's load stabilising, simplified).

The paper estimates external hand forces with a generalised momentum observer. At the centroidal
level that observer reads: the robot's linear momentum p = m·v_com obeys ṗ = m·g + f_feet + f_ext,
so r(t) = K·(p(t) - p(0) - ∫(m·g + f_feet + r) dt) converges to f_ext with bandwidth K (1/s),
with no differentiation of noisy velocities. The foot forces come from the six-axis sensors, which
do not feel the sole plates below them: their weight is left out of m·g (`sensed_mass`).
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY_VECTOR = np.array([0.0, 0.0, -9.81])


class ExternalForceObserver:
    """First-order momentum observer of the non-foot external force on the robot (world frame, N)."""

    def __init__(self, mass: float, sensed_mass: float | None = None, gain: float = 20.0):
        self.mass, self.gain = mass, gain
        self.sensed_mass = mass if sensed_mass is None else sensed_mass
        self._weight = (self.sensed_mass * GRAVITY_VECTOR).tolist()
        self._estimate = [0.0, 0.0, 0.0]
        self._integral = [0.0, 0.0, 0.0]
        self._p0 = [0.0, 0.0, 0.0]

    @property
    def estimate(self) -> np.ndarray:
        """The external force estimate (world, N)."""
        return np.array(self._estimate)

    def reset(self, com_velocity) -> None:
        self._p0 = (self.mass * np.asarray(com_velocity, float)).tolist()
        self._integral = [0.0, 0.0, 0.0]
        self._estimate = [0.0, 0.0, 0.0]

    def update(self, com_velocity, foot_force_total, dt: float) -> list[float]:
        """One step with the measured CoM velocity and the total sole force (world; sequences of 3
        floats); returns the estimate as a list. Plain floats: this runs every control tick and
        numpy's per-call overhead dominates 3-vectors."""
        v, f, i, p0 = com_velocity, foot_force_total, self._integral, self._p0
        w, r, m, k = self._weight, self._estimate, self.mass, self.gain
        i[0] += dt * (w[0] + f[0] + r[0])
        i[1] += dt * (w[1] + f[1] + r[1])
        i[2] += dt * (w[2] + f[2] + r[2])
        self._estimate = [k * (m * v[0] - p0[0] - i[0]), k * (m * v[1] - p0[1] - i[1]), k * (m * v[2] - p0[2] - i[2])]
        return self._estimate


def load_compensation(force, point, com, mass: float, limit: float = 0.06) -> list[float]:
    """CoM offset (x, y, 0) that keeps the ZMP where it was when `force` acts at `point`.

    The force's moment about the CoM's ground projection, τ = (point - c₀) × f, moves the ZMP by
    (τ_y, -τ_x)/N; moving the CoM by (-τ_y, τ_x)/(m·g) cancels it. Plain floats (it runs every
    control tick), in numpy's order of operations; the norm is numpy's dot, whose rounding differs
    from a sum of squares.
    """
    fx, fy, fz = force
    dx, dy, dz = point[0] - com[0], point[1] - com[1], point[2] - 0.0
    weight = mass * 9.81
    offset = np.array((-(dz * fx - dx * fz) / weight, (dy * fz - dz * fy) / weight))
    norm = math.sqrt(offset.dot(offset))
    if norm > limit:
        offset *= limit / norm
    ox, oy = offset.tolist()
    return [ox, oy, 0.0]
