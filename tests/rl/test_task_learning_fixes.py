"""What D4PG needs from a task environment: eq. 6's l, a fitted support, standardised inputs, a
residual that starts at the default FSM and stays there until the critic says otherwise."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from learner_batches import LAYOUT
from learner_batches import replay_batch as _batch
from learner_batches import small_spec as _spec

import locoman.env
from locoman.paths import PROJECT_ROOT
from locoman.rl import checkpoint
from locoman.rl.learner import D4PGLearner, random_shift, to_tensors
from locoman.rl.policy import load_policy, policy_meta
from locoman.rl.train import with_task_support
from locoman.spec.training import TrainingSpec

TASKS = PROJECT_ROOT / "tasks"
REACH = TASKS / "examples" / "reach.yaml"


def _ls(env, seed: int, steps: int = 100) -> list[tuple[int, bool, str | None]]:
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        out.append((info["distance_to_goal"], info["success"], info["failure_reason"]))
        if terminated or truncated:
            return out
    raise AssertionError("the episode did not end")


@pytest.mark.slow
def test_eq6_l_is_zero_only_for_the_step_that_completes_the_task(tmp_path):
    completed = _ls(locoman.env.make_env(REACH, randomize=False), seed=0)
    assert completed == [(1, False, None), (0, True, None)]  # into the terminal stage, then done

    limited = tmp_path / "limited.yaml"  # the stage limit ends it after the first stage
    limited.write_text(REACH.read_text() + "episode: {max_stages: 1}\n")
    [(l_limit, success, reason)] = _ls(locoman.env.make_env(limited, randomize=False), seed=0)
    assert (l_limit, success) == (2, False) and "stage limit" in reason  # 'left' never counted as done

    shoved = tmp_path / "shove.yaml"  # a fall inside the terminal stage
    shoved.write_text((TASKS / "examples" / "stand.yaml").read_text().replace("[0.0, 80.0, 0.0]", "[0.0, 2000.0, 0.0]"))
    [(l_fall, success, reason)] = _ls(locoman.env.make_env(shoved), seed=0)
    assert (l_fall, success) == (1, False) and reason.startswith("fell")  # the terminal stage still had to be run


@pytest.mark.slow
def test_task_limits_terminate_and_the_clock_shows_them(tmp_path):
    limited = tmp_path / "limited.yaml"
    limited.write_text(REACH.read_text() + "episode: {max_stages: 1, max_time: 20.0}\n")
    env = locoman.env.make_env(limited, randomize=False)
    obs, _ = env.reset(seed=0)
    assert obs["clock"].tolist() == [0.0, 0.0]
    obs, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
    assert terminated and not truncated  # no bootstrap past the task's own limit
    assert obs["clock"][1] == 1.0 and 0.0 < obs["clock"][0] * 20.0 == pytest.approx(info["sim_time_s"], abs=1e-5)


def test_the_critic_support_follows_each_paper_task_reward_terms():
    spec = TrainingSpec()
    box = with_task_support(spec, str(TASKS / "load_carrying.yaml"))
    door = with_task_support(spec, str(TASKS / "door_opening.yaml"))
    # box: events fall -5 and success +10 once; lift's prop_height 10 x +-0.5 m and grip 2 x [0, 1];
    # stage_done 3.7 in all ...
    assert box.support() == pytest.approx((-18.72, 25.92))
    assert door.support() == pytest.approx((-37.61, 41.71))  # approach: stance_to -4 x [0, 2] m
    assert with_task_support(TrainingSpec(v_min=-1.0, v_max=1.0), str(REACH)).support() == (-1.0, 1.0)
    assert with_task_support(spec, "gym:Pendulum-v1").support() == (-150.0, 150.0)
    scaled = with_task_support(TrainingSpec(reward_scale=0.5), str(TASKS / "load_carrying.yaml"))
    assert scaled.support() == pytest.approx((-9.36, 12.96))


def test_standardisation_from_the_replay_is_kept_by_a_saved_policy(tmp_path):
    learner = D4PGLearner(LAYOUT, 2, _spec())
    batch = to_tensors(_batch())
    learner.fit_normalization(batch["obs"])
    encoder = learner.net.policy.encoder
    assert set(encoder.standardize) == {"proprio"}  # the stage one-hot stays as it is
    standardized = encoder.standardize["proprio"](batch["obs"]["proprio"])
    assert (
        standardized.mean(dim=0).abs().max() < 1e-4 and (standardized.std(dim=0, unbiased=False) - 1).abs().max() < 1e-3
    )
    target = learner.target.policy.encoder.standardize["proprio"]
    assert torch.equal(target.mean, encoder.standardize["proprio"].mean)  # the target net sees the same inputs

    space = type("Box", (), {"low": np.full(2, -1.0), "high": np.full(2, 1.0)})
    payload = {
        "policy_meta": policy_meta(LAYOUT, space, learner.spec.network, "test"),
        "policy": learner.net.policy.state_dict(),
    }
    checkpoint.save_best(tmp_path, payload, {"learner_step": 1})
    loaded = load_policy(tmp_path)
    obs = {key: value[0].numpy() for key, value in batch["obs"].items()}
    with torch.no_grad():
        expected = learner.net.policy({key: value[:1] for key, value in batch["obs"].items()})[0].numpy()
    assert np.allclose(loaded.normalized(obs), expected, atol=1e-6)
    # the statistics are parameters (they reach the actors with the weights) that no optimiser moves
    before = encoder.standardize["proprio"].mean.clone()
    learner.update(batch, torch.ones(32))
    assert torch.equal(encoder.standardize["proprio"].mean, before)


def test_the_policy_waits_for_the_critic_then_moves():
    learner = D4PGLearner(LAYOUT, 2, _spec(actor_delay=2))
    head = [p.clone() for p in learner.net.policy.head.parameters()]
    critic = [p.clone() for p in learner.net.critic.parameters()]
    batch = to_tensors(_batch())
    for _ in range(2):
        learner.update(batch, torch.ones(32))
    assert all(torch.equal(a, b) for a, b in zip(head, learner.net.policy.head.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(critic, learner.net.critic.parameters()))
    learner.update(batch, torch.ones(32))
    assert not all(torch.equal(a, b) for a, b in zip(head, learner.net.policy.head.parameters()))


def test_the_residual_penalty_pulls_the_policy_towards_zero():
    """TD3+BC with the zero residual as the demonstration: with a critic that does not care about
    the action, the actor loss is mean(a^2) alone and drives a saturated policy back to zero."""
    spec = _spec(residual_alpha=2.5, policy_lr=1e-2, critic_lr=1e-12)  # a critic that stays as set
    learner = D4PGLearner(LAYOUT, 2, spec)
    with torch.no_grad():
        learner.net.policy.head[-2].bias.fill_(2.0)  # tanh(2) = 0.96: a saturated residual
        for parameter in learner.net.critic.head[-1].parameters():  # Q(s, a) = const: no action gradient
            parameter.zero_()
    batch = to_tensors(_batch())
    first = learner.net.policy(batch["obs"]).abs().mean().item()
    for _ in range(100):
        learner.update(batch, torch.ones(32))
    assert first > 0.9 and learner.net.policy(batch["obs"]).abs().mean().item() < 0.2
    diagnostics = learner.diagnostics(batch["obs"]["stage"])
    assert set(diagnostics["residual_by_stage"]) == {0, 1} and diagnostics["residual_saturated"] == 0.0


def test_twin_critics_value_an_action_by_the_lower_mean_in_the_actor_and_in_the_diagnostics():
    """The actor maximises the lower twin's E[Z]; the diagnostic Q(s, pi(s)) - Q(s, 0) reads the
    same lower twin for both terms, so a policy that outputs the zero residual gains exactly 0."""
    learner = D4PGLearner(LAYOUT, 2, _spec(twin_critic=True, critic_lr=1e-12))  # critics that stay as set
    batch = to_tensors(_batch())
    learner.fit_normalization(batch["obs"])
    with torch.no_grad():
        seen = learner.critic_features(learner.net.policy.features(batch["obs"])[0], batch["obs"])
        action = torch.rand(32, 2) * 2 - 1
        means = [
            (torch.softmax(critic(seen, action), dim=1) * learner.atoms).sum(dim=1)
            for critic in (learner.net.critic, learner.net.critic2)
        ]
        assert not torch.allclose(means[0], means[1])  # two critics that disagree
        assert torch.equal(learner.expected_q(seen, action), torch.minimum(means[0], means[1]))
        for parameter in learner.net.policy.head[-2].parameters():  # tanh(0): the zero residual
            parameter.zero_()
    learner.update(batch, torch.ones(32))
    assert learner.diagnostics()["q_gain_over_zero"] == pytest.approx(0.0, abs=1e-5)


def test_random_shift_moves_each_image_by_at_most_pad_pixels():
    image = torch.arange(8 * 8, dtype=torch.float32).reshape(1, 8, 8).repeat(64, 1, 1)
    shifted = random_shift(image, 2)
    assert shifted.shape == image.shape and torch.equal(random_shift(image, 0), image)
    # the centre pixel (row 4, col 4 = 36) moves by dy * 8 + dx with |dy|, |dx| <= 2
    offsets = {int(v) - 36 for v in shifted[:, 4, 4]}
    assert offsets <= {dy * 8 + dx for dy in range(-2, 3) for dx in range(-2, 3)} and len(offsets) > 5


@pytest.mark.slow
def test_a_zero_residual_is_the_default_fsm_exactly():
    """The environment with every action 0 runs the file's FSM, bit for bit as `locoman run`'s
    default (TaskRunner with no action) does for the same episode seed."""
    from locoman.env.episode import TaskRunner

    env = locoman.env.make_env(REACH)
    env.reset(seed=5)
    seed = env.runner.seed
    rewards, stages = [], []
    done = False
    while not done:
        _, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        rewards.append(reward)
        stages.append((info["completed_stage"], info["done_by"], info["sim_time_s"]))
        done = terminated or truncated
    result = TaskRunner(env.spec_task).run_episode(seed)
    assert rewards == [o.reward for o in result.stages]
    assert [(s, by) for s, by, _ in stages] == [(o.stage, o.done_by) for o in result.stages]
    assert stages[-1][2] == pytest.approx(result.sim_time_s, abs=1e-12)


def test_the_state_estimator_learns_from_depth_and_travels_with_the_policy(tmp_path):
    """aux_weight > 0: the policy estimates the privileged state (here: where a bright square lies
    in the image) from its encoder features; only the auxiliary loss trains the estimator, and a
    loaded policy rebuilds it from the checkpoint's aux_size."""
    rng = np.random.default_rng(0)
    rows = 128
    fields = _batch(rows)
    column = rng.integers(0, 12, rows)
    depth = np.full((rows, 16, 16), 2.0, np.float32)
    for row, c in enumerate(column):
        depth[row, 6:10, c : c + 4] = 0.5
    fields["obs/depth"] = fields["next_obs/depth"] = depth
    fields["obs/privileged"] = fields["next_obs/privileged"] = column[:, None].astype(np.float32) * 0.02
    learner = D4PGLearner(LAYOUT, 2, _spec(aux_weight=1.0, critic_lr=1e-3), aux_size=1)
    batch = to_tensors(fields)
    learner.fit_normalization(batch["obs"])
    first = learner.update(batch, torch.ones(rows))[0]["aux_loss"]
    for _ in range(150):
        metrics, _ = learner.update(batch, torch.ones(rows))
    assert first > 0.5 and metrics["aux_loss"] < 0.2 * first
    assert learner.diagnostics()["aux_rmse"][0] < 0.5 * 0.02 * column.std()

    space = type("Box", (), {"low": np.full(2, -1.0), "high": np.full(2, 1.0)})
    payload = {
        "policy_meta": policy_meta(LAYOUT, space, learner.spec.network, "test", aux_size=1),
        "policy": learner.net.policy.state_dict(),
    }
    checkpoint.save_best(tmp_path, payload, {"learner_step": 1})
    loaded = load_policy(tmp_path)
    obs = {key: value[0].numpy() for key, value in batch["obs"].items() if key != "privileged"}
    with torch.no_grad():
        expected = learner.net.policy({key: value[:1] for key, value in batch["obs"].items()})[0].numpy()
    assert loaded.network.aux_size == 1 and np.allclose(loaded.normalized(obs), expected, atol=1e-6)


def test_the_asymmetric_critic_reads_the_true_state_and_the_policy_does_not():
    """asymmetric_critic: the critic's input carries the standardised privileged state where the
    policy reads its estimate; changing only the privileged state changes Q, never the action."""
    rows = 16
    fields = _batch(rows)
    privileged = np.random.default_rng(1).standard_normal((rows, 1)).astype(np.float32)
    fields["obs/privileged"] = fields["next_obs/privileged"] = privileged
    learner = D4PGLearner(LAYOUT, 2, _spec(aux_weight=1.0, asymmetric_critic=True), aux_size=1)
    batch = to_tensors(fields)
    learner.fit_normalization(batch["obs"])
    features, _ = learner.net.policy.features(batch["obs"])
    seen = learner.critic_features(features, batch["obs"])
    assert torch.allclose(seen[:, -1], learner.net.aux_target(batch["obs"]["privileged"])[:, 0])
    assert torch.equal(seen[:, :-1], features[:, :-1])
    moved = dict(batch["obs"], privileged=batch["obs"]["privileged"] + 3.0)
    action = learner.net.policy(batch["obs"])
    assert torch.equal(learner.net.policy(moved), action)
    q = learner.net.critic(seen, action)
    assert not torch.allclose(learner.net.critic(learner.critic_features(features, moved), action), q)
    learner.update(batch, torch.ones(rows))  # a whole step runs with it
    with pytest.raises(ValueError, match="asymmetric_critic needs aux_weight"):
        TrainingSpec(asymmetric_critic=True)


def test_the_privileged_state_is_the_props_in_the_robot_frame():
    env = locoman.env.make_env(TASKS / "load_carrying.yaml", randomize=False)
    obs, info = env.reset(seed=0)
    assert "privileged" not in obs and env.privileged_size == info["privileged"].shape[0] == 8 + 3
    box, table = info["privileged"][:8], info["privileged"][8:]
    # the paper's default box (0.5, 0, 0.7) and the table top, seen from between the feet (4 cm ahead
    # of the start position)
    assert box[:3] == pytest.approx([0.46, 0.0, 0.7], abs=0.01)
    assert box[3:6] == pytest.approx([0.2, 0.2, 0.2]) and box[6:] == pytest.approx([0.0, 1.0], abs=1e-3)
    assert table == pytest.approx([0.61, 0.0, 0.6], abs=0.01) and table[0] - box[0] == pytest.approx(0.15, abs=1e-3)
    door = locoman.env.make_env(TASKS / "door_opening.yaml", randomize=False)
    _, info = door.reset(seed=0)
    assert door.privileged_size == 5 and info["privileged"][3:] == pytest.approx([0.0, 0.0], abs=1e-3)
