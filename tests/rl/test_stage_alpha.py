"""`residual_alpha_stages`: TD3+BC's alpha per stage, so that the pull towards the zero residual can
be weaker where the correction decides the episode and stay as it is elsewhere."""

from __future__ import annotations

import pytest
import torch
from learner_batches import LAYOUT, replay_batch, small_spec

from locoman.rl.actor import stage_alphas
from locoman.rl.envs import check_fits, make_env
from locoman.rl.learner import D4PGLearner, to_tensors
from locoman.spec.training import TrainingConfigError, TrainingSpec


def _losses(stage_alpha, seed: int = 0) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)  # the same networks for every learner
    learner = D4PGLearner(LAYOUT, 2, small_spec(residual_alpha=2.5), stage_alpha=stage_alpha)
    return learner.losses(to_tensors(replay_batch()), torch.ones(32))


def test_each_frame_takes_its_stages_alpha():
    batch = to_tensors(replay_batch())
    plain, same, staged = _losses(None), _losses([2.5, 2.5]), _losses([2.5, 40.0])
    assert torch.allclose(same["actor_loss"], plain["actor_loss"], atol=1e-6)  # 2.5 everywhere is residual_alpha

    q, action = staged["q_policy"], staged["policy_action"]
    floor = 0.01 * 10.0  # of the support [-5, 5]
    alpha = torch.where(batch["obs"]["stage"][:, 1] > 0, 40.0, 2.5)
    expected = -(alpha / q.abs().mean().clamp(min=floor) * q).mean() + action.pow(2).mean()
    assert torch.allclose(staged["actor_loss"], expected, atol=1e-5)
    assert not torch.allclose(staged["actor_loss"], plain["actor_loss"])


def _trained_action(stage_alpha) -> tuple[float, float]:
    """Mean first action component of stage 1's and stage 0's frames after 150 actor updates
    against a critic whose Q rises with that component (the critic itself does not learn)."""
    torch.manual_seed(0)
    spec = small_spec(residual_alpha=0.05, policy_lr=3e-3, critic_lr=1e-12)
    learner = D4PGLearner(LAYOUT, 2, spec, stage_alpha=stage_alpha)
    atoms = learner.atoms

    def critic(features, action):  # the top atom's logit grows with a_0
        logits = torch.zeros(action.shape[0], atoms.numel())
        logits[:, -1] = 3.0 + 2.0 * action[:, 0]
        return logits

    learner.net.critic.forward = critic  # type: ignore[method-assign]
    batch = to_tensors(replay_batch())
    for _ in range(150):
        learner.update(batch, torch.ones(32))
    with torch.no_grad():
        action = learner.net.policy(batch["obs"])[:, 0]
    in_stage_1 = batch["obs"]["stage"][:, 1] > 0
    return action[in_stage_1].mean().item(), action[~in_stage_1].mean().item()


def test_a_larger_alpha_lets_its_stages_residual_follow_the_critic():
    """alpha 5 for stage 1: its residual goes where the critic says; stage 0 (alpha 0.05) stays near
    zero, as both stages do with 0.05 everywhere."""
    stage_1, stage_0 = _trained_action([0.05, 5.0])
    assert stage_1 > 0.9 and abs(stage_0) < 0.2
    stage_1, stage_0 = _trained_action(None)
    assert abs(stage_1) < 0.2 and abs(stage_0) < 0.2


def test_the_stages_are_named_and_need_residual_alpha_and_the_stage_one_hot():
    with pytest.raises(ValueError, match="residual_alpha_stages needs residual_alpha"):
        TrainingSpec(residual_alpha_stages={"grasp": 20.0})
    with pytest.raises(ValueError, match="greater than 0"):
        TrainingSpec(residual_alpha=10.0, residual_alpha_stages={"grasp": 0.0})

    env = make_env("tasks/examples/reach.yaml")
    try:
        names = list(env.unwrapped.stage_names)
        with pytest.raises(TrainingConfigError, match=r"residual_alpha_stages: 'grsp' not a stage of reach\.yaml"):
            check_fits(TrainingSpec(residual_alpha=10.0, residual_alpha_stages={"grsp": 20.0}), env, "reach.yaml")
        spec = TrainingSpec(residual_alpha=10.0, residual_alpha_stages={names[-1]: 20.0})
        check_fits(spec, env, "reach.yaml")
        assert stage_alphas(env, spec) == [10.0] * (len(names) - 1) + [20.0]
        assert stage_alphas(env, TrainingSpec(residual_alpha=10.0)) is None
    finally:
        env.close()
    env = make_env("gym:Pendulum-v1")
    try:
        with pytest.raises(TrainingConfigError, match="it has no stages: it needs a task file"):
            check_fits(TrainingSpec(residual_alpha=1.0, residual_alpha_stages={"grasp": 2.0}), env, "gym:Pendulum-v1")
    finally:
        env.close()
    with pytest.raises(ValueError, match="one per stage of the stage one-hot"):
        D4PGLearner(LAYOUT, 2, small_spec(residual_alpha=1.0), stage_alpha=[1.0, 2.0, 3.0])
