"""A small observation layout and a random replay batch for learner tests (tests/rl puts itself on sys.path)."""

from __future__ import annotations

import numpy as np

from locoman.spec.training import TrainingSpec

LAYOUT = {"depth": (16, 16), "proprio": (3,), "stage": (2,)}


def replay_batch(rows: int = 32, seed: int = 0) -> dict[str, np.ndarray]:
    """Replay fields of `rows` random transitions of LAYOUT, action size 2; proprio in mixed scales."""
    rng = np.random.default_rng(seed)
    obs = {
        "depth": rng.uniform(0, 2, (rows, 16, 16)).astype(np.float32),
        "proprio": (rng.standard_normal((rows, 3)) * [300.0, 1.0, 0.01] + [600.0, 0.0, 0.1]).astype(np.float32),
        "stage": np.eye(2, dtype=np.float32)[rng.integers(0, 2, rows)],
    }
    fields = {f"obs/{k}": v for k, v in obs.items()} | {f"next_obs/{k}": v for k, v in obs.items()}
    fields |= {
        "action": rng.uniform(-1, 1, (rows, 2)).astype(np.float32),
        "reward": rng.standard_normal(rows).astype(np.float32),
        "discount": np.full(rows, 0.99, np.float32),
    }
    return fields


def small_spec(**values) -> TrainingSpec:
    """Training settings with networks small enough for LAYOUT (`network` entries add to those)."""
    network = {"conv_kernel": 4, "conv_stride": 2, "visual_layers": [16, 16]} | values.pop("network", {})
    return TrainingSpec(network=network, v_min=-5, v_max=5, **values)
