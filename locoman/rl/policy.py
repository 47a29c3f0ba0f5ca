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

from locoman.rl.checkpoint import load_policy_payload
from locoman.rl.envs import ActionScaler, as_dict
from locoman.rl.networks import Policy
from locoman.spec.training import NetworkSpec


def policy_meta(layout: dict, action_space, network: NetworkSpec, target: str, aux_size: int = 0) -> dict[str, Any]:
    return {
        "layout": {key: list(shape) for key, shape in layout.items()},
        "action_low": [float(x) for x in action_space.low],
        "action_high": [float(x) for x in action_space.high],
        "network": network.model_dump_json(),
        "target": target,
        "aux_size": int(aux_size),
    }


class LoadedPolicy:
    """Deterministic pi_theta(s), mapped onto the environment's action bounds."""

    def __init__(self, payload: dict, info: dict | None = None):
        meta = payload["policy_meta"]
        self.layout = {key: tuple(shape) for key, shape in meta["layout"].items()}
        self.target = meta["target"]
        self.info = info or {}
        self.network = Policy(self.layout, len(meta["action_low"]), NetworkSpec.model_validate_json(meta["network"]),
                              int(meta.get("aux_size", 0)))
        self.network.load_state_dict(payload["policy"])
        self.network.eval()
        self.scaler = ActionScaler(np.array(meta["action_low"]), np.array(meta["action_high"]))

    def normalized(self, obs: Any) -> np.ndarray:
        """The action in [-1, 1]^d (the network's output)."""
        obs = as_dict(obs)
        missing = set(self.layout) - set(obs)
        if missing:
            raise ValueError(f"observation lacks {sorted(missing)} (the policy was trained on {sorted(self.layout)})")
        with torch.no_grad():
            batch = {key: torch.from_numpy(obs[key].reshape(self.layout[key]))[None] for key in self.layout}
            return self.network(batch)[0].numpy()

    def __call__(self, obs: Any) -> np.ndarray:
        return self.scaler(self.normalized(obs))


def load_policy(path: str | Path, which: str = "best") -> LoadedPolicy:
    """The policy of a run directory (its best checkpoint, else the latest) or of a checkpoint file."""
    payload, info = load_policy_payload(Path(path), which=which)
    if "policy_meta" not in payload:
        raise ValueError(f"{path}: not a locoman policy checkpoint")
    return LoadedPolicy(payload, info)

