"""Minimum-jerk (constant-jerk profile, paper §6.3) interpolation of task targets."""

from __future__ import annotations

import numpy as np

#: identities that samples start from: `np.eye` costs ~1.4 µs a call, a copy (or a sum) ~0.3 µs,
#: and the samples are taken every control tick
_EYE3, _EYE4 = np.eye(3), np.eye(4)


def min_jerk(s: float) -> tuple[float, float]:
    """Progress and its derivative (per unit of normalised time) of 10s³ - 15s⁴ + 6s⁵ on s in [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


class _Slerp:
    """R0 · exp(alpha · log(R0ᵀ R1)) between two fixed rotations: the logarithm is taken once."""

    def __init__(self, R0: np.ndarray, R1: np.ndarray):
        self.R0, self.R1 = R0, R1
        dR = R0.T @ R1
        self.angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))
        self.K = None
        if self.angle < 1e-9:
            return
        axis = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * np.sin(self.angle))
        if np.pi - self.angle < 1e-6:  # axis from the symmetric part at 180 degrees
            axis = np.sqrt(np.clip((np.diag(dR) + 1) / 2, 0, None))
        self.K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])

    def __call__(self, alpha: float) -> np.ndarray:
        K = self.K
        if K is None:
            return self.R1.copy() if alpha >= 1 else self.R0.copy()
        a = alpha * self.angle
        return self.R0 @ (_EYE3 + np.sin(a) * K + (1 - np.cos(a)) * K @ K)  # ((1 - cos a) K) K: keep the order


class MinJerkVector:
    """A vector moving from `start` to `goal` in `duration` s along a minimum-jerk profile."""

    def __init__(self, start, goal, t0: float, duration: float):
        self.start, self.goal = np.asarray(start, float).copy(), np.asarray(goal, float).copy()
        self.t0, self.duration = t0, max(duration, 0.0)
        self._end: tuple[np.ndarray, np.ndarray] | None = None  # the sample from the end on: it no longer moves

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(value, velocity) at time t."""
        end = self._end
        if end is not None and t - self.t0 >= self.duration:
            return end[0].copy(), end[1].copy()
        if self.duration <= 0:
            value, velocity = self.goal.copy(), np.zeros_like(self.goal)
        else:
            s, ds = min_jerk((t - self.t0) / self.duration)
            if t - self.t0 >= self.duration:
                ds = 0.0
            delta = self.goal - self.start
            value, velocity = self.start + s * delta, ds * delta / self.duration
        if t - self.t0 >= self.duration:
            self._end = (value.copy(), velocity.copy())
        return value, velocity

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration


class MinJerkPose:
    """A 4x4 pose: position by minimum jerk, orientation by slerp with the same progress."""

    def __init__(self, start: np.ndarray, goal: np.ndarray, t0: float, duration: float):
        self.start, self.goal = np.array(start, float), np.array(goal, float)
        self.position = MinJerkVector(self.start[:3, 3], self.goal[:3, 3], t0, duration)
        self.orientation = _Slerp(self.start[:3, :3], self.goal[:3, :3])
        self.t0, self.duration = t0, max(duration, 0.0)
        self._delta = self.position.goal - self.position.start
        self._end: np.ndarray | None = None  # the pose from the end on (most targets hold still)

    def sample(self, t: float) -> np.ndarray:
        done = t - self.t0 >= self.duration
        if done and self._end is not None:
            return self._end.copy()
        T = _EYE4.copy()
        if self.duration <= 0:
            s = 1.0
            T[:3, 3] = self.position.goal
        else:  # `position.sample`'s value, without the velocity a pose does not use
            s = min_jerk((t - self.t0) / self.duration)[0]
            T[:3, 3] = self.position.start + s * self._delta
        T[:3, :3] = self.orientation(s)
        if done:
            self._end = T.copy()
        return T

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration
