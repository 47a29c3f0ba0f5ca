"""Training targets: `gym:ENV_ID` (any Gymnasium task with a Box action) or a locoman task file.

Inside locoman.rl every observation is a dict of float32 arrays (a Box observation is {"obs": x})
and every action is in [-1, 1]^d; `ActionScaler` maps it onto the environment's Box.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from locoman.rl.networks import ObservationLayout
from locoman.spec.training import TrainingConfigError, TrainingSpec


class TargetError(Exception):
    """A TARGET that cannot be trained on; the message is one line for the CLI (exit code 2)."""


def is_task_file(target: str) -> bool:
    return not target.startswith("gym:")


def make_env(target: str, **kwargs: Any):
    """A Gymnasium environment for `target` (a task file needs `locoman.env.make_env`, issue 5)."""
    import gymnasium

    if not is_task_file(target):
        env_id = target[len("gym:") :]
        try:
            env = gymnasium.make(env_id, **kwargs)
        except gymnasium.error.Error as error:
            raise TargetError(f"gym:{env_id}: {str(error).splitlines()[0]}") from None
        except ImportError as error:  # e.g. MuJoCo or Box2D tasks without their extras
            raise TargetError(f"gym:{env_id}: {error}") from None
    else:
        if not Path(target).is_file():
            raise TargetError(f"{target}: no such task file (or use gym:ENV_ID for a Gymnasium task)")
        import locoman.env

        factory = getattr(locoman.env, "make_env", None)
        if factory is None:
            raise TargetError(
                f"{target}: training on task files needs the task environment locoman.env.make_env, "
                "which this installation does not provide yet (issue 5); try a gym:ENV_ID target"
            )
        env = factory(target, **kwargs)
    if not isinstance(env.action_space, gymnasium.spaces.Box):
        raise TargetError(f"{target}: D4PG needs a continuous (Box) action space, got {env.action_space}")
    return env


def observation_layout(space) -> ObservationLayout:
    """key -> shape of the observation dict the networks are built for."""
    import gymnasium

    if isinstance(space, gymnasium.spaces.Box):
        return {"obs": tuple(space.shape)}
    if isinstance(space, gymnasium.spaces.Dict):
        layout = {}
        for key, sub in space.spaces.items():
            if not isinstance(sub, gymnasium.spaces.Box):
                raise TargetError(f"observation '{key}': only Box entries are supported, got {sub}")
            layout[key] = tuple(sub.shape)
        return layout
    raise TargetError(f"observation space {space}: only Box or Dict of Box is supported")


def as_dict(obs: Any) -> dict[str, np.ndarray]:
    if isinstance(obs, dict):
        return {key: np.asarray(value, dtype=np.float32) for key, value in obs.items()}
    return {"obs": np.asarray(obs, dtype=np.float32)}


class ActionScaler:
    """[-1, 1]^d (the tanh policy's range) <-> the environment's Box [low, high]."""

    def __init__(self, low: np.ndarray, high: np.ndarray):
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        finite = np.isfinite(self.low) & np.isfinite(self.high)
        self.center = np.where(finite, (self.high + self.low) / 2, 0.0)
        self.half = np.where(finite, (self.high - self.low) / 2, 1.0)

    def __call__(self, action: np.ndarray) -> np.ndarray:
        return (self.center + self.half * np.clip(action, -1.0, 1.0)).astype(np.float32)


def episode_success(info: dict) -> bool | None:
    """Whether the task says the episode succeeded (info['success'] or 'is_success'); None: unknown."""
    for key in ("success", "is_success"):
        if key in info:
            return bool(info[key])
    return None


def _check_stage_names(setting: str, named: Iterable[str], env, target: str) -> None:
    """TrainingConfigError unless every stage `setting` names is a stage of `env` and its observation
    has the stage one-hot that tells a frame's stage."""
    names = list(getattr(env.unwrapped, "stage_names", []))
    unknown = [name for name in named if name not in names]
    if unknown:
        raise TrainingConfigError(
            f"{setting}: {', '.join(map(repr, unknown))} not a stage of {target}"
            + (f" (stages: {', '.join(names)})" if names else " (it has no stages: it needs a task file)")
        )
    if "stage" not in getattr(env.observation_space, "spaces", {}):
        raise TrainingConfigError(f"{setting}: {target}'s observation has no stage one-hot (observation.stage_onehot)")


def check_fits(spec: TrainingSpec, env, target: str) -> None:
    """TrainingConfigError unless the settings that depend on the environment fit `env`: a per-index
    `sigma` (one std per action index), `focus` (task files only; sub-ranges of the task's), `aux_stages` and
    `residual_alpha_stages` (stages of the task) and a separate state estimator (a depth image to read)."""
    size = env.action_space.shape[0]
    if isinstance(spec.sigma, list) and len(spec.sigma) != size:
        raise TrainingConfigError(
            f"sigma lists {len(spec.sigma)} values for {target}'s action of {size}; "
            "give one std per action index, or one number for all"
        )
    for where, case in spec.focus.active():
        ranges = getattr(env.unwrapped, "focus_ranges", None)
        if ranges is None:
            raise TrainingConfigError(f"focus: {target} has no randomised parameters to focus (it needs a task file)")
        try:
            ranges(case.randomize)
        except ValueError as error:
            raise TrainingConfigError(f"{'.'.join(['focus', *map(str, where), 'randomize'])}: {error}") from None
    if spec.aux_weight > 0 and spec.aux_stages:
        _check_stage_names("aux_stages", spec.aux_stages, env, target)
    if spec.residual_alpha_stages:
        _check_stage_names("residual_alpha_stages", spec.residual_alpha_stages, env, target)
    if spec.aux_weight > 0 and spec.network.estimator == "separate":
        spaces = getattr(env.observation_space, "spaces", {})
        if not any(len(space.shape) in (2, 3) for space in spaces.values()):
            raise TrainingConfigError(
                f"network.estimator 'separate': {target}'s observation has no depth image to read"
            )
