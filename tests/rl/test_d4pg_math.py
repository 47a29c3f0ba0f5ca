"""The maths a user relies on: the categorical projection, N-step returns, the learner's gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from locoman.rl.learner import D4PGLearner, categorical_projection, to_tensors
from locoman.rl.replay import NStepBuilder
from locoman.spec.training import TrainingSpec

ATOMS = torch.linspace(-25.0, 25.0, 51)  # spacing exactly 1


def _random_probs(rows: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.softmax(3 * torch.randn(rows, len(ATOMS), generator=generator), dim=1)


@settings(max_examples=60, deadline=None)
@given(st.floats(-100, 100), st.floats(0, 1), st.integers(0, 10_000))
def test_projection_conserves_probability_mass(reward, discount, seed):
    probs = _random_probs(4, seed)
    projected = categorical_projection(probs, torch.full((4,), reward), torch.full((4,), discount), ATOMS)
    assert torch.all(projected >= 0)
    assert torch.allclose(projected.sum(dim=1), torch.ones(4), atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(st.floats(-5, 5), st.floats(0, 0.8), st.integers(0, 10_000))
def test_projection_preserves_the_mean_when_nothing_is_clipped(reward, discount, seed):
    probs = _random_probs(4, seed)  # R + discount * z stays within [-25, 25] for |R| <= 5, discount <= 0.8
    projected = categorical_projection(probs, torch.full((4,), reward), torch.full((4,), discount), ATOMS)
    expected = reward + discount * (probs * ATOMS).sum(dim=1)
    assert torch.allclose((projected * ATOMS).sum(dim=1), expected, atol=1e-4)


def test_target_exactly_on_an_atom_keeps_all_its_mass_there():
    probs = torch.zeros(1, 51)
    probs[0, 28] = 1.0  # z = 3
    projected = categorical_projection(probs, torch.tensor([2.0]), torch.tensor([1.0]), ATOMS)
    assert projected[0, 30].item() == pytest.approx(1.0)  # 2 + 3 = 5 is atom 30
    assert projected.sum().item() == pytest.approx(1.0)
    terminal = categorical_projection(_random_probs(1, 0), torch.tensor([-7.0]), torch.tensor([0.0]), ATOMS)
    assert terminal[0, 18].item() == pytest.approx(1.0)  # a terminal target is the return itself


def test_projection_between_atoms_splits_linearly_and_clips_at_the_support():
    probs = torch.zeros(1, 51)
    probs[0, 25] = 1.0  # z = 0
    between = categorical_projection(probs, torch.tensor([0.25]), torch.tensor([1.0]), ATOMS)
    assert between[0, 25].item() == pytest.approx(0.75) and between[0, 26].item() == pytest.approx(0.25)
    clipped = categorical_projection(_random_probs(1, 1), torch.tensor([1000.0]), torch.tensor([0.9]), ATOMS)
    assert clipped[0, -1].item() == pytest.approx(1.0)


def _obs(value: float) -> dict[str, np.ndarray]:
    return {"obs": np.array([value], dtype=np.float32)}


def test_n_step_return_in_mid_episode():
    builder = NStepBuilder(n_step=3, discount=0.5)
    builder.reset(_obs(0))
    out = []
    for t, reward in enumerate([1.0, 2.0, 3.0, 4.0]):
        out += builder.step(np.zeros(1), reward, _obs(t + 1), terminated=False, truncated=False)
    assert len(out) == 2  # one transition per step once the window is full
    assert out[0].reward == pytest.approx(1 + 0.5 * 2 + 0.25 * 3)
    assert out[0].discount == pytest.approx(0.125)
    assert out[0].obs["obs"][0] == 0 and out[0].next_obs["obs"][0] == 3
    assert out[1].reward == pytest.approx(2 + 0.5 * 3 + 0.25 * 4)


@pytest.mark.parametrize("terminated", [True, False])
def test_n_step_at_episode_end_termination_is_not_truncation(terminated):
    builder = NStepBuilder(n_step=3, discount=0.5, reward_scale=0.1)
    builder.reset(_obs(0))
    out = builder.step(np.zeros(1), 10.0, _obs(1), False, False)
    out += builder.step(np.zeros(1), 20.0, _obs(2), terminated=terminated, truncated=not terminated)
    assert len(out) == 2  # the short tails are flushed at the episode end
    assert [t.reward for t in out] == pytest.approx([1.0 + 0.5 * 2.0, 2.0])  # scaled by 0.1
    assert all(t.next_obs["obs"][0] == 2 for t in out)
    if terminated:
        assert [t.discount for t in out] == [0.0, 0.0]  # no bootstrap past a terminal state
    else:
        assert [t.discount for t in out] == pytest.approx([0.25, 0.5])  # a time limit still bootstraps


def _batch(rows: int, value: float, action: float, reward: float, discount: float) -> dict:
    fields = {
        "obs/obs": np.full((rows, 1), value, np.float32),
        "next_obs/obs": np.full((rows, 1), value, np.float32),
        "action": np.full((rows, 1), action, np.float32),
        "reward": np.full(rows, reward, np.float32),
        "discount": np.full(rows, discount, np.float32),
    }
    return to_tensors(fields)


def test_learner_finds_the_best_action_of_a_one_step_bandit():
    """Reward -(a - 0.5)^2 / terminal: the critic learns it and the actor climbs to a = 0.5."""
    spec = TrainingSpec(
        v_min=-3,
        v_max=1,
        policy_lr=1e-3,
        critic_lr=1e-3,
        seed=3,
        network={"policy_layers": [32], "critic_layers": [64, 64]},
    )
    learner = D4PGLearner({"obs": (1,)}, 1, spec)
    rng = np.random.default_rng(0)
    for _ in range(600):
        actions = rng.uniform(-1, 1, size=(128, 1)).astype(np.float32)
        batch = _batch(128, 1.0, 0.0, 0.0, 0.0)
        batch["action"] = torch.from_numpy(actions)
        batch["reward"] = torch.from_numpy(-((actions[:, 0] - 0.5) ** 2))
        learner.update(batch, torch.ones(128))
    with torch.no_grad():
        best = learner.net.policy({"obs": torch.ones(1, 1)})[0, 0].item()
    assert best == pytest.approx(0.5, abs=0.1)


def test_both_losses_train_the_shared_depth_encoder_but_only_the_critic_loss_trains_the_critic():
    layout = {"depth": (64, 64), "proprio": (47,), "stage": (5,)}
    spec = TrainingSpec(network={"conv_stride": 4})
    learner = D4PGLearner(layout, 6, spec)
    rows = 8
    fields = {
        f"{group}/{key}": np.random.default_rng(1).random((rows, *shape), dtype=np.float32)
        for group in ("obs", "next_obs")
        for key, shape in layout.items()
    }
    fields.update(
        action=np.zeros((rows, 6), np.float32),
        reward=np.ones(rows, np.float32),
        discount=np.full(rows, 0.9, np.float32),
    )
    losses = learner.losses(to_tensors(fields), torch.ones(rows))
    encoder, policy, critic = (learner.groups[name] for name in ("encoder", "policy", "critic"))

    losses["actor_loss"].backward(retain_graph=True)
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder[:2])  # conv weight and bias
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy)
    assert all(p.grad is None for p in critic)  # the actor loss never moves the critic

    learner.optimizer.zero_grad(set_to_none=True)
    losses["critic_loss"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder[:2])
    assert all(p.grad is None for p in policy)
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in critic)


def test_hard_target_update_copies_every_period_and_soft_moves_by_tau():
    batch = _batch(16, 0.5, 0.1, 1.0, 0.9)
    hard = D4PGLearner({"obs": (1,)}, 1, TrainingSpec(target_update="hard", target_period=3))
    before = [p.clone() for p in hard.target.parameters()]
    for _ in range(2):
        hard.update(batch, torch.ones(16))
    assert all(torch.equal(a, b) for a, b in zip(before, hard.target.parameters()))
    hard.update(batch, torch.ones(16))
    assert all(torch.equal(a, b) for a, b in zip(hard.net.parameters(), hard.target.parameters()))

    soft = D4PGLearner({"obs": (1,)}, 1, TrainingSpec(tau=0.25))
    target_before = [p.clone() for p in soft.target.parameters()]
    soft.update(batch, torch.ones(16))
    for old, online, new in zip(target_before, soft.net.parameters(), soft.target.parameters()):
        assert torch.allclose(new, old + 0.25 * (online - old), atol=1e-6)


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_target_policy_smoothing_moves_the_target_action_by_at_most_the_clip(noise):
    """TD3's smoothing: the critic's target reads the target policy's action plus clipped noise."""
    spec = TrainingSpec(target_noise=noise, target_noise_clip=0.1, seed=1)
    learner = D4PGLearner({"obs": (1,)}, 1, spec)
    seen: list[torch.Tensor] = []
    learner.target.critic.register_forward_hook(lambda module, args, out: seen.append(args[1].detach()))
    batch = _batch(64, 0.5, 0.1, 1.0, 0.9)
    batch["obs"] = batch["next_obs"] = {"obs": torch.randn(64, 1, generator=torch.Generator().manual_seed(2))}
    learner.losses(batch, torch.ones(64))
    with torch.no_grad():
        clean = learner.target.policy(batch["next_obs"])
    moved = (seen[0] - clean).abs()
    assert moved.max() <= 0.1 + 1e-6
    assert seen[0].abs().max() <= 1.0
    if noise:
        assert moved.min() > 0 and moved.mean() > 0.05  # noise of std 1 clipped at 0.1: mostly at the clip
    else:
        assert torch.equal(seen[0], clean)
