"""A trained policy as a plain callable: `load_policy(RUN_DIR or .pt)(obs) -> action`.

This is what `locoman run TASK --policy RUN_DIR` and `locoman eval` use. The checkpoint carries
what is needed to rebuild the network (observation layout, action bounds, network sizes), so no
training code or task file is needed to act, and loading never executes code (weights_only).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from locoman.env.episode import TaskNotExecutable
from locoman.rl.checkpoint import CheckpointError, load_policy_payload
from locoman.rl.envs import ActionScaler, as_dict
from locoman.rl.networks import Policy, PolicyEnsemble
from locoman.spec.training import NetworkSpec


def policy_meta(
    layout: dict,
    action_space,
    network: NetworkSpec,
    target: str,
    aux_size: int = 0,
    aux_stages: list[int] | None = None,
) -> dict[str, Any]:
    return {
        "layout": {key: list(shape) for key, shape in layout.items()},
        "action_low": [float(x) for x in action_space.low],
        "action_high": [float(x) for x in action_space.high],
        "network": network.model_dump_json(),
        "target": target,
        "aux_size": int(aux_size),
        "aux_stages": [int(index) for index in aux_stages or []],
    }


class ObservationMismatch(TaskNotExecutable):
    """The policy was trained on other observations than the environment gives (one line).

    A TaskNotExecutable, so `locoman run` reports it as the task it cannot run with this policy.
    """


def _layout_text(layout: dict) -> str:
    return "{" + ", ".join(f"{key}: {tuple(shape)}" for key, shape in sorted(layout.items())) + "}"


def _difference(key: str, trained: tuple, given: tuple | None, task: Any) -> str:
    """How one observation entry of a task differs from what the policy reads, naming the field."""
    observation = task.observation
    if key == "proprio" and given is not None:
        return (
            f"observation.proprio: the task's {len(observation.proprio)} terms give {given[0]} values, "
            f"the policy reads {trained[0]}"
        )
    if key == "depth":
        wanted = "x".join(str(n) for n in trained)
        if given is None:
            return f"observation.depth: the task has none, the policy reads {wanted} images"
        return f"observation.depth.size: the task's is {list(given)}, the policy reads {wanted} images"
    if key == "stage":
        if given is None:
            return f"observation.stage_onehot: false in the task, the policy reads a one-hot of {trained[0]} stages"
        return f"stages: the task has {given[0]} (its stage one-hot), the policy reads {trained[0]}"
    if key == "clock" and given is None:
        return "observation.clock: false in the task, the policy reads the clock"
    if given is None:
        entries = ", ".join(observation.shapes(len(task.stages)))
        return f"{key}: the task's observation has no such entry (it has {entries}), the policy reads {trained}"
    return f"{key}: the task gives {given}, the policy reads {trained}"


class LoadedPolicy:
    """Deterministic pi_theta(s), mapped onto the environment's action bounds: one network, or the
    mean action of an ensemble's (`members` of them, one observation layout and action bounds)."""

    def __init__(self, payload: dict, info: dict | None = None, source: str | Path = "the policy"):
        meta = payload["policy_meta"]
        self.source = str(source)
        self.layout = {key: tuple(shape) for key, shape in meta["layout"].items()}
        self.target = meta["target"]
        self.info = info or {}

        def network(weights: dict) -> Policy:
            policy = Policy(
                self.layout,
                len(meta["action_low"]),
                NetworkSpec.model_validate_json(meta["network"]),
                int(meta.get("aux_size", 0)),
                [int(index) for index in meta.get("aux_stages", [])],
            )
            policy.load_state_dict(weights)
            return policy

        ensemble = payload.get("ensemble")  # `selection.ensemble`: the members' weights, the best first
        self.members = len(ensemble) if ensemble else 1
        self.network: Policy | PolicyEnsemble = (
            PolicyEnsemble([network(weights) for weights in ensemble]) if ensemble else network(payload["policy"])
        )
        self.network.eval()
        self.scaler = ActionScaler(np.array(meta["action_low"]), np.array(meta["action_high"]))
        self._checked: frozenset | None = None

    def check_layout(self, layout: dict) -> None:
        """ObservationMismatch unless `layout` (key -> shape) is the one the policy was trained on."""
        layout = {key: tuple(shape) for key, shape in layout.items()}
        if layout == self.layout:
            return
        ours, theirs = set(self.layout), set(layout)
        differences = []
        if ours - theirs:
            differences.append(f"only the policy has {sorted(ours - theirs)}")
        if theirs - ours:
            differences.append(f"only the environment has {sorted(theirs - ours)}")
        shapes = [
            f"{key} {self.layout[key]} vs {layout[key]}"
            for key in sorted(ours & theirs)
            if self.layout[key] != layout[key]
        ]
        if shapes:
            differences.append(f"other shapes: {', '.join(shapes)}")
        raise ObservationMismatch(
            f"{self.source} was trained on observations {_layout_text(self.layout)} (target {self.target}), "
            f"the environment gives {_layout_text(layout)}: {'; '.join(differences)}"
        )

    @property
    def action_size(self) -> int:
        return len(self.scaler.low)

    def check_task(self, task: Any) -> None:
        """ObservationMismatch (one line) unless the validated task gives every observation entry
        the policy reads, in its shape, and takes the policy's action size: said before an episode
        runs, in the task file's words, not as a tensor shape error."""
        shapes = task.observation.shapes(len(task.stages))
        differences = [
            _difference(key, self.layout[key], shapes.get(key), task)
            for key in sorted(self.layout)
            if shapes.get(key) != self.layout[key]
        ]
        if max(1, task.action_size) != self.action_size:
            differences.append(f"action_size: the task's is {task.action_size}, the policy gives {self.action_size}")
        if differences:
            raise ObservationMismatch(
                f"{self.source} (trained on {self.target}) does not fit: {'; '.join(differences)}"
            )

    def _batch(self, obs: Any) -> dict[str, torch.Tensor]:
        """One observation as a batch of one, checked against the layout the policy was trained on."""
        obs = as_dict(obs)
        signature = frozenset((key, value.shape) for key, value in obs.items())
        if signature != self._checked:  # once per kind of observation, not per step
            if any(key not in obs or obs[key].shape != shape for key, shape in self.layout.items()):
                self.check_layout({key: value.shape for key, value in obs.items()})  # says what differs
            self._checked = signature  # entries the policy does not read are ignored
        return {key: torch.from_numpy(obs[key].reshape(self.layout[key]))[None] for key in self.layout}

    def normalized(self, obs: Any) -> np.ndarray:
        """The action in [-1, 1]^d (the network's output)."""
        with torch.no_grad():
            return self.network(self._batch(obs))[0].numpy()

    def estimate(self, obs: Any) -> np.ndarray:
        """The policy's estimate of the privileged state (`aux_weight`), in standard deviations of its
        run's training statistics (which the run's step checkpoints hold, not the policy)."""
        with torch.no_grad():
            return self.network.estimate(self._batch(obs))[0].numpy()

    def __call__(self, obs: Any) -> np.ndarray:
        return self.scaler(self.normalized(obs))


def load_policy(path: str | Path, which: str = "best") -> LoadedPolicy:
    """The policy of a run directory (its best checkpoint, else the latest) or of a checkpoint file.

    Anything wrong with the files is a CheckpointError (a ValueError) of one line naming `path`.
    """
    payload, info = load_policy_payload(Path(path), which=which)
    if not isinstance(payload, dict) or "policy_meta" not in payload:
        raise CheckpointError(f"{path}: not a locoman policy checkpoint (no policy_meta)")
    try:
        return LoadedPolicy(payload, info, source=path)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as error:  # a foreign or edited payload
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise CheckpointError(
            f"{path}: not a usable locoman policy checkpoint ({type(error).__name__}: {reason})"
        ) from None
