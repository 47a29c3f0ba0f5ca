"""Proprioceptive observation terms: what the robot knows about itself (paper Fig. 4: 47 values).

Each term registered in the language (`locoman.spec.observation.proprio_terms`) has a function
here under the same name, returning exactly `size` values in the units the registry documents.
Positions and orientations are in the episode's start frame (the robot frame at t = 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from locoman.env.signals import Signals, effector_geoms
from locoman.spec.observation import proprio_terms
from locoman.spec.registry import implementation_binder

ProprioFunction = Callable[[Signals], np.ndarray]
proprio_functions: dict[str, ProprioFunction] = {}

#: A foot counts as in contact above this normal force (N).
CONTACT_FORCE = 20.0


_bind_proprio = implementation_binder(proprio_terms, proprio_functions)


def proprio(name: str) -> Callable[[ProprioFunction], ProprioFunction]:
    """`@proprio(name)`: the implementation of the registered proprioceptive term `name`."""
    return _bind_proprio(name)


def rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def _start_rotation(s: Signals) -> np.ndarray:
    return s.start_frame[:3, :3].T


def _pose(s: Signals, frame: str) -> np.ndarray:
    T = s.start_inverse() @ s.frame_pose(frame)
    return np.r_[T[:3, 3], rpy(T[:3, :3])]


@proprio("com_position")
def _com_position(s: Signals) -> np.ndarray:
    return s.in_start_frame(s.state().com)


@proprio("com_velocity")
def _com_velocity(s: Signals) -> np.ndarray:
    return _start_rotation(s) @ np.asarray(s.state().com_velocity)


@proprio("trunk_orientation")
def _trunk_orientation(s: Signals) -> np.ndarray:
    return rpy(_start_rotation(s) @ s.state().trunk_rotation)


@proprio("trunk_angular_velocity")
def _trunk_angular_velocity(s: Signals) -> np.ndarray:
    state = s.state()
    gyro = state.imu_gyro if state.imu_gyro is not None else state.base_angular_velocity
    return np.asarray(gyro, float)


def _side_pose(kind: str, side: str) -> ProprioFunction:
    return lambda s: _pose(s, getattr(getattr(s.controller.description, kind), side))


for _side in ("left", "right"):
    proprio(f"{_side}_hand_pose")(_side_pose("hands", _side))
    proprio(f"{_side}_foot_pose")(_side_pose("feet", _side))


def _foot_force(side: str) -> ProprioFunction:
    def read(s: Signals) -> np.ndarray:
        import mujoco

        frame = getattr(s.controller.description.feet, side)
        geoms = effector_geoms(s, frame)
        model, data = s.sim.model, s.sim.data
        wrench, total, moment = np.zeros(6), 0.0, np.zeros(2)
        for index in range(data.ncon):
            contact = data.contact[index]
            if int(contact.geom[0]) in geoms or int(contact.geom[1]) in geoms:
                mujoco.mj_contactForce(model, data, index, wrench)
                total += abs(wrench[0])
                moment += abs(wrench[0]) * np.asarray(contact.pos[:2])
        if total < 1e-6:
            return np.zeros(3)
        T_foot = s.frame_pose(frame)
        cop_world = np.r_[moment / total, T_foot[2, 3]]
        cop = (np.linalg.inv(T_foot) @ np.r_[cop_world, 1.0])[:2]  # in the sole frame
        return np.array([total, cop[0], cop[1]])

    return read


for _side in ("left", "right"):
    proprio(f"{_side}_foot_force")(_foot_force(_side))


@proprio("hand_load")
def _hand_load(s: Signals) -> np.ndarray:
    return _start_rotation(s) @ np.asarray(s.controller.external_force(), float)


@proprio("foot_contact")
def _foot_contact(s: Signals) -> np.ndarray:
    return np.array(
        [float(proprio_functions[f"{side}_foot_force"](s)[0] > CONTACT_FORCE) for side in ("left", "right")]
    )


def proprioception(terms: list[str], s: Signals) -> np.ndarray:
    values = [np.asarray(proprio_functions[name](s), np.float64).reshape(-1) for name in terms]
    out = np.concatenate(values) if values else np.zeros(0)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


def missing_terms(terms: list[str]) -> list[Any]:
    return [t for t in terms if t not in proprio_functions]
