"""Walking references from PlaCo's walk pattern generator (LIPM/ZMP preview), and a DCM stabiliser.

A walk stage asks for `steps` footsteps of (dx, dy, dθ); the whole walk is planned when the stage
starts, from where the feet and the CoM reference are (the planner's horizon covers it), off the
control loop (`locoman.wbc.planner`). The stabiliser closes the loop on the measured CoM (paper
§6.3, DESIGN 5b).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import placo

if TYPE_CHECKING:
    from locoman.wbc.planner import WalkTable

GRAVITY = 9.81


@dataclass
class WalkParameters:
    """Gait settings for PlaCo's `HumanoidParameters` (lengths in m, durations in s)."""

    single_support_duration: float = 0.40
    single_support_timesteps: int = 10  # the planner's dt = single_support_duration / this
    double_support_ratio: float = 0.25
    startend_double_support_ratio: float = 1.5
    foot_height: float = 0.05
    foot_rise_ratio: float = 0.2
    trunk_pitch: float = 0.0
    feet_spacing: float = 0.18  # the hips are 0.18 m apart
    zmp_margin: float = 0.02
    max_dx_forward: float = 0.30
    max_dx_backward: float = 0.15
    max_dy: float = 0.10
    max_dtheta: float = 0.40
    planned_timesteps: int = 800  # long enough for any walk stage to be planned in one go

    def to_placo(self, foot_length: float, foot_width: float, com_height: float) -> placo.HumanoidParameters:
        p = placo.HumanoidParameters()
        p.single_support_duration = self.single_support_duration
        p.single_support_timesteps = self.single_support_timesteps
        p.double_support_ratio = self.double_support_ratio
        p.startend_double_support_ratio = self.startend_double_support_ratio
        p.planned_timesteps = self.planned_timesteps
        p.walk_com_height = com_height
        p.walk_foot_height = self.foot_height
        p.walk_trunk_pitch = self.trunk_pitch
        p.walk_foot_rise_ratio = self.foot_rise_ratio
        p.foot_length = foot_length
        p.foot_width = foot_width
        p.feet_spacing = self.feet_spacing
        p.zmp_margin = self.zmp_margin
        p.walk_max_dx_forward = self.max_dx_forward
        p.walk_max_dx_backward = self.max_dx_backward
        p.walk_max_dy = self.max_dy
        p.walk_max_dtheta = self.max_dtheta
        return p


def _planar(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


def _yaw(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


def plan_footsteps(
    T_left: np.ndarray,
    T_right: np.ndarray,
    dx: float,
    dy: float,
    dtheta: float,
    steps: int,
    feet_spacing: float,
    min_spacing: float,
) -> tuple[list, list[str]]:
    """Footsteps that move the stance by exactly `steps` × (dx, dy, dθ), then close the feet.

    The stance frame (midway between the feet, x along their mean heading) advances by the
    rigid motion (dx, dy, dθ) per step, expressed in its own frame, so constant steps walk an arc.
    Step j puts the swing foot (alternating, led by the foot on the side of motion) beside stance
    j; a last step brings the other foot beside the final stance. A foot never lands closer than
    `min_spacing` to the support foot's centre line (lateral walking). Returns (poses, sides),
    the two current feet first (the first swing foot, then the other).
    """
    yaw = np.arctan2(T_left[1, 0] + T_right[1, 0], T_left[0, 0] + T_right[0, 0])
    mid = (T_left[:3, 3] + T_right[:3, 3]) / 2
    stance = _planar(mid[0], mid[1], yaw)
    step = _planar(dx, dy, dtheta)
    offset = {"left": _planar(0, feet_spacing / 2, 0), "right": _planar(0, -feet_spacing / 2, 0)}
    feet = {"left": T_left.copy(), "right": T_right.copy()}
    swing = "right" if dy < 0 or (dy == 0 and dtheta < 0) else "left"
    other = "right" if swing == "left" else "left"
    poses, sides = [feet[swing].copy(), feet[other].copy()], [swing, other]  # PlaCo's order: the first swing foot first
    for j in range(steps + 1):
        if j < steps:
            stance = stance @ step
        support = "right" if swing == "left" else "left"
        target = stance @ offset[swing]
        # keep the swing foot on its own side of the support foot
        local = np.linalg.inv(feet[support]) @ target
        sign = 1.0 if swing == "left" else -1.0
        if sign * local[1, 3] < min_spacing:
            local[1, 3] = sign * min_spacing
            target = feet[support] @ local
        feet[swing] = target
        poses.append(target.copy())
        sides.append(swing)
        swing = support
    return poses, sides


class WalkPlan:
    """A walk under way: its planned table (`locoman.wbc.planner.WalkTable`), sampled by time since `t_start`.

    The control tick reads the table by index, with the references it needs every tick as plain
    floats and a version number per foot and trunk reference that changes only when the
    reference does (a support foot's target is not resent).
    """

    def __init__(self, table: WalkTable, t_start: float):
        self.table, self.t_start = table, t_start
        self.duration, self.omega, self.sample_dt = table.duration, table.omega, table.sample_dt
        self.plan_time_s, self.sample_time_s = table.plan_time_s, table.sample_time_s
        self.footstep_poses = list(table.footsteps)
        self.dcm = table.com + table.com_velocity / self.omega
        self.com_list, self.dcm_list = table.com.tolist(), self.dcm.tolist()
        left, right = table.left_in_contact.tolist(), table.right_in_contact.tolist()
        self.left_in_contact, self.right_in_contact = left, right
        both, only = ("left", "right"), {(True, False): ("left",), (False, True): ("right",), (False, False): ()}
        self.support = [both if a and b else only[(a, b)] for a, b in zip(left, right)]
        self.versions = [self._versions(table.T_left), self._versions(table.T_right), self._versions(table.R_trunk)]
        self._last = len(self.com_list) - 1

    @staticmethod
    def _versions(samples: np.ndarray) -> list[int]:
        changed = (samples[1:] != samples[:-1]).reshape(len(samples) - 1, -1).any(axis=1)
        return np.concatenate([[0], np.cumsum(changed)]).tolist()

    def index(self, t: float) -> int:
        """The table row for time t: the nearest sample (ticks fall on the grid)."""
        tau = t - self.t_start
        tau = 0.0 if tau < 0.0 else self.duration if tau > self.duration else tau
        k = round(tau / self.sample_dt)
        return k if k < self._last else self._last

    def done(self, t: float) -> bool:
        return t - self.t_start >= self.duration


@dataclass
class DcmStabiliser:
    """CoM command correction from the measured state: com_cmd = com_ref - k_dcm (ξ_meas - ξ_ref) + k_i ∫(com_ref - com_meas).

    Shifting the commanded CoM against the DCM error moves the ZMP the way that pulls the DCM
    back (LIPM); the leaky integral removes the steady lag of compliant position servos.
    Horizontal (x, y) only.
    """

    k_dcm: float = 0.2
    k_integral: float = 1.0  # 1/s
    leak: float = 0.2  # 1/s
    max_offset: float = 0.04  # m
    _integral: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def reset(self) -> None:
        self._integral = [0.0, 0.0]

    def correction(self, com_ref, dcm_ref, com_meas, com_vel_meas, omega: float, dt: float) -> tuple[float, float]:
        """(x, y) CoM offset; the arguments are sequences of floats (lists are fastest: this runs every tick)."""
        i = self._integral
        rx, ry = com_ref[0], com_ref[1]
        mx, my = com_meas[0], com_meas[1]
        i[0] += dt * ((rx - mx) - self.leak * i[0])
        i[1] += dt * ((ry - my) - self.leak * i[1])
        ox = -self.k_dcm * (mx + com_vel_meas[0] / omega - dcm_ref[0]) + self.k_integral * i[0]
        oy = -self.k_dcm * (my + com_vel_meas[1] / omega - dcm_ref[1]) + self.k_integral * i[1]
        norm = (ox * ox + oy * oy) ** 0.5
        if norm > self.max_offset:
            ox, oy = ox * self.max_offset / norm, oy * self.max_offset / norm
        return ox, oy
