"""`policy_average`: evaluation, the kept candidates and best.pt hold a Polyak average of the policy,
while the actors explore with the learner's own."""

from __future__ import annotations

import pytest
import torch
from learner_batches import LAYOUT, replay_batch, small_spec

from locoman.rl import checkpoint
from locoman.rl.learner import D4PGLearner, to_tensors
from locoman.rl.metrics import read_metrics
from locoman.rl.train import train
from locoman.spec.training import TrainingSpec


def _batch() -> dict:
    return to_tensors(replay_batch())


def _spec(**values) -> TrainingSpec:
    return small_spec(**values)


def _flat(module: torch.nn.Module) -> torch.Tensor:
    return torch.nn.utils.parameters_to_vector(module.parameters()).detach().clone()


def test_the_average_is_the_exponential_moving_average_of_the_learners_policy():
    learner = D4PGLearner(LAYOUT, 2, _spec(policy_average=0.9, policy_lr=1e-2))
    batch = _batch()
    learner.fit_normalization(batch["obs"])
    assert torch.equal(_flat(learner.average), _flat(learner.net.policy))  # the standardised start
    expected = _flat(learner.net.policy)
    for _ in range(20):
        learner.update(batch, torch.ones(32))
        expected = 0.9 * expected + 0.1 * _flat(learner.net.policy)
    assert torch.allclose(_flat(learner.average), expected, atol=1e-6)
    assert (_flat(learner.average) - _flat(learner.net.policy)).abs().max() > 1e-3  # it lags the policy
    assert learner.evaluated_policy() is learner.average

    # a checkpoint carries the average; a resumed learner goes on from it
    resumed = D4PGLearner(LAYOUT, 2, _spec(policy_average=0.9, policy_lr=1e-2))
    resumed.load_state_dict(learner.state_dict())
    assert torch.equal(_flat(resumed.average), _flat(learner.average))


def test_without_policy_average_the_learners_policy_is_evaluated():
    learner = D4PGLearner(LAYOUT, 2, _spec())
    assert learner.average is None and learner.evaluated_policy() is learner.net.policy
    assert "average" not in learner.state_dict()
    with pytest.raises(ValueError):
        _spec(policy_average=1.0)  # an average that never moves


PENDULUM = TrainingSpec(
    min_replay=50,
    batch_size=16,
    samples_per_insert=16,
    eval_period=25,
    eval_episodes=1,
    checkpoint_period=50,
    log_period=50,
    policy_lr=1e-3,
    network={"policy_layers": [16], "critic_layers": [16]},
    selection={"candidates": 3, "episodes": 1},
)


def test_a_run_evaluates_and_keeps_the_average_in_process(tmp_path):
    run = tmp_path / "run"
    train("gym:Pendulum-v1", run, 150, PENDULUM.model_copy(update={"policy_average": 0.95}), actors=0)
    payload, _, _ = checkpoint.load_latest(run, with_replay=False)
    average, online = payload["learner"]["average"], payload["learner"]["net"]
    assert all(torch.equal(payload["policy"][key], average[key]) for key in average)
    assert any(not torch.equal(average[key], online[f"policy.{key}"]) for key in average)


def test_the_evaluator_process_evaluates_the_average(tmp_path):
    """An average that hardly moves: every policy the evaluator process evaluated is the starting
    policy (the same return on the same seed), where the learner's own policy moved away from it."""
    run = tmp_path / "run"
    spec = PENDULUM.model_copy(update={"policy_average": 1 - 1e-7, "eval_process": True})
    train("gym:Pendulum-v1", run, 400, spec, actors=1)
    returns = [row["mean_return"] for row in read_metrics(run) if row["kind"] == "eval"]
    assert len(returns) >= 3 and max(returns) - min(returns) < 0.1, returns
    kept = [checkpoint.load_candidate(sidecar)[0]["policy"] for _, sidecar in checkpoint.candidates(run)]
    payload, _, _ = checkpoint.load_latest(run, with_replay=False)
    online = {key[len("policy.") :]: value for key, value in payload["learner"]["net"].items() if key[:7] == "policy."}
    for policy in kept:
        moved = max((policy[key] - online[key]).abs().max().item() for key in policy)
        spread = max((policy[key] - kept[0][key]).abs().max().item() for key in policy)
        assert spread < 1e-4 < moved
