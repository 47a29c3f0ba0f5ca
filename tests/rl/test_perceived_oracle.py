"""benchmarks/stage_corrections.py --perceived: the oracle reads a trained policy's state estimate,
turned back into the state's units with the statistics its run's checkpoint holds."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import torch
from learner_batches import LAYOUT

from locoman.paths import PROJECT_ROOT
from locoman.rl import checkpoint
from locoman.rl.learner import D4PGLearner, to_tensors
from locoman.rl.policy import policy_meta
from locoman.spec.training import TrainingSpec

SPACE = type("Box", (), {"low": np.full(2, -1.0), "high": np.full(2, 1.0)})


def _benchmark():
    spec = importlib.util.spec_from_file_location("stage_corrections", PROJECT_ROOT / "benchmarks/stage_corrections.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _saved_run(run, aux_size: int):
    spec = TrainingSpec(
        network={"conv_kernel": 4, "conv_stride": 2, "visual_layers": [16, 16]},
        v_min=-5,
        v_max=5,
        aux_weight=1.0 if aux_size else 0.0,
    )
    learner = D4PGLearner(LAYOUT, 2, spec, aux_size=aux_size)
    rng = np.random.default_rng(0)
    obs = {
        "obs/depth": rng.uniform(0, 2, (32, 16, 16)).astype(np.float32),
        "obs/proprio": rng.standard_normal((32, 3)).astype(np.float32),
        "obs/stage": np.eye(2, dtype=np.float32)[rng.integers(0, 2, 32)],
    }
    if aux_size:  # the box's state, metres: far from the standardised units the estimator outputs
        obs["obs/privileged"] = (rng.standard_normal((32, aux_size)) * 0.05 + 0.4).astype(np.float32)
    learner.fit_normalization(to_tensors(obs)["obs"])
    payload = {
        "policy_meta": policy_meta(LAYOUT, SPACE, spec.network, "test", aux_size),
        "policy": learner.net.policy.state_dict(),
        "learner": learner.state_dict(),
    }
    checkpoint.save(run, 10, payload, None, {})
    return learner


def test_the_estimate_is_read_in_the_states_units(tmp_path):
    learner = _saved_run(tmp_path, aux_size=3)
    perceive = _benchmark().Perception(str(tmp_path))  # the run directory: its newest checkpoint
    obs = {"depth": np.full((16, 16), 1.0, np.float32), "proprio": np.zeros(3, np.float32), "stage": np.eye(2)[0]}
    seen = perceive({**obs, "stage": obs["stage"].astype(np.float32)})
    with torch.no_grad():
        batch = {key: torch.from_numpy(np.asarray(value, np.float32))[None] for key, value in obs.items()}
        policy = learner.net.policy
        standardised = policy.estimate(batch)[0]
    target = learner.net.aux_target
    assert np.allclose(seen, (standardised * target.std + target.mean).numpy(), atol=1e-5)
    assert abs(float(np.mean(seen)) - 0.4) < 0.3  # metres around the state's mean, not standard units


def test_a_checkpoint_without_a_state_estimate_is_refused_in_one_line(tmp_path):
    _saved_run(tmp_path, aux_size=0)
    with pytest.raises(SystemExit, match="aux_weight > 0"):
        _benchmark().Perception(str(tmp_path / "checkpoints" / "step-000000010.pt"))
    with pytest.raises(SystemExit, match="no such run directory"):
        _benchmark().Perception(str(tmp_path / "missing"))
