"""The state estimate of `aux_weight`, shaped by `aux_stages` (which stages' frames train it, and
where the heads read it) and `network.estimator: separate` (its own depth encoder)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from learner_batches import LAYOUT, replay_batch, small_spec

from locoman.rl import checkpoint
from locoman.rl.envs import check_fits, make_env
from locoman.rl.learner import D4PGLearner, to_tensors
from locoman.rl.policy import load_policy, policy_meta
from locoman.spec.training import TrainingConfigError, TrainingSpec

ROWS = 128


def _square_batch(seed: int = 0) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Stage-0 frames: the privileged value says where a dark square lies in the depth image.
    Stage-1 frames: the same images, the privileged value noise that no image can tell."""
    rng = np.random.default_rng(seed)
    fields = replay_batch(ROWS, seed)
    column = rng.integers(0, 12, ROWS)
    depth = np.full((ROWS, 16, 16), 2.0, np.float32)
    for row, c in enumerate(column):
        depth[row, 6:10, c : c + 4] = 0.5
    stage = np.eye(2, dtype=np.float32)[np.arange(ROWS) % 2]
    privileged = np.where(stage[:, :1] > 0, column[:, None] * 0.02, rng.normal(0.0, 0.2, (ROWS, 1)))
    for prefix in ("obs", "next_obs"):
        fields[f"{prefix}/depth"], fields[f"{prefix}/stage"] = depth, stage
        fields[f"{prefix}/privileged"] = privileged.astype(np.float32)
    return fields, column


def _learner(**values) -> D4PGLearner:
    spec = small_spec(aux_weight=1.0, critic_lr=1e-3, **values)
    return D4PGLearner(LAYOUT, 2, spec, aux_size=1, aux_stages=[0] if spec.aux_stages else [])


def test_aux_stages_train_the_estimate_on_their_frames_and_the_heads_read_zeros_elsewhere():
    fields, column = _square_batch()
    learner = _learner(aux_stages=["grasp"])
    batch = to_tensors(fields)
    learner.fit_normalization(batch["obs"])
    stage0 = batch["obs"]["stage"][:, 0] > 0
    # the targets' statistics are those of the stage's frames
    assert learner.net.aux_target.std.item() == pytest.approx(float(np.std(column[::2] * 0.02)), rel=1e-4)

    # the other stage's privileged values do not enter the loss
    noisy = dict(fields, **{"obs/privileged": fields["obs/privileged"] + 5.0 * (fields["obs/stage"][:, 1:] > 0)})
    torch.manual_seed(0)
    before = learner.losses(batch, torch.ones(ROWS))["aux_loss"].item()
    torch.manual_seed(0)
    assert learner.losses(to_tensors(noisy), torch.ones(ROWS))["aux_loss"].item() == pytest.approx(before)

    for _ in range(150):
        metrics, _ = learner.update(batch, torch.ones(ROWS))
    assert metrics["aux_loss"] < 0.2 * before
    assert learner.diagnostics()["aux_rmse"][0] < 0.5 * 0.02 * column[::2].std()  # on the stage's frames

    features, estimate = learner.net.policy.features(batch["obs"])
    assert torch.equal(features[~stage0, -1], torch.zeros(int((~stage0).sum())))
    assert torch.equal(features[stage0, -1], estimate[stage0, 0].detach())


def test_a_separate_estimator_has_its_own_encoder_that_only_the_auxiliary_loss_moves(tmp_path):
    fields, _ = _square_batch(1)
    learner = _learner(network={"estimator": "separate"})
    policy = learner.net.policy
    assert policy.estimator_encoder is not None and set(policy.estimator_encoder.depth) == {"depth"}
    assert not policy.estimator_encoder.vectors  # depth images only
    batch = to_tensors(fields)
    learner.fit_normalization(batch["obs"])
    losses = learner.losses(batch, torch.ones(ROWS))

    (losses["critic_loss"] + losses["actor_loss"]).backward(retain_graph=True)
    assert all(p.grad is None or not p.grad.any() for p in policy.estimator_encoder.parameters())
    assert any(p.grad is not None and p.grad.any() for p in policy.encoder.parameters())
    learner.optimizer.zero_grad(set_to_none=True)
    losses["aux_loss"].backward()
    assert all(p.grad is None or not p.grad.any() for p in policy.encoder.parameters())
    assert all(p.grad is not None for p in policy.estimator_encoder.parameters())

    learner.optimizer.zero_grad(set_to_none=True)
    before = [p.clone() for p in policy.estimator_encoder.parameters()]
    learner.update(batch, torch.ones(ROWS))  # the optimiser holds the separate encoder
    assert any(not torch.equal(b, p) for b, p in zip(before, policy.estimator_encoder.parameters(), strict=True))

    # a saved policy rebuilds the separate encoder from its network settings
    space = type("Box", (), {"low": np.full(2, -1.0), "high": np.full(2, 1.0)})
    meta = policy_meta(LAYOUT, space, learner.spec.network, "test", aux_size=1)
    checkpoint.save_best(tmp_path, {"policy_meta": meta, "policy": policy.state_dict()}, {"learner_step": 1})
    loaded = load_policy(tmp_path)
    obs = {key: value[0].numpy() for key, value in batch["obs"].items() if key != "privileged"}
    with torch.no_grad():
        expected = policy.estimate({key: value[:1] for key, value in batch["obs"].items()})[0].numpy()
    assert loaded.network.estimator_encoder is not None
    assert np.allclose(loaded.estimate(obs), expected, atol=1e-6)


def test_a_saved_policy_keeps_its_aux_stages(tmp_path):
    fields, _ = _square_batch(2)
    learner = _learner(aux_stages=["grasp"])
    batch = to_tensors(fields)
    learner.fit_normalization(batch["obs"])
    space = type("Box", (), {"low": np.full(2, -1.0), "high": np.full(2, 1.0)})
    meta = policy_meta(LAYOUT, space, learner.spec.network, "test", aux_size=1, aux_stages=[0])
    checkpoint.save_best(tmp_path, {"policy_meta": meta, "policy": learner.net.policy.state_dict()}, {})
    loaded = load_policy(tmp_path)
    assert loaded.network.aux_stages == [0]
    for row in (0, 1):  # stage 0, stage 1
        obs = {key: value[row].numpy() for key, value in batch["obs"].items() if key != "privileged"}
        with torch.no_grad():
            expected = learner.net.policy({key: value[row : row + 1] for key, value in batch["obs"].items()})
        assert np.allclose(loaded.normalized(obs), expected[0].numpy(), atol=1e-6)


def test_the_settings_need_an_estimate_and_the_stages_and_depth_they_name():
    with pytest.raises(ValueError, match="aux_stages needs aux_weight > 0"):
        TrainingSpec(aux_stages=["grasp"])
    with pytest.raises(ValueError, match=r"network\.estimator needs aux_weight > 0"):
        TrainingSpec(network={"estimator": "separate"})
    with pytest.raises(ValueError, match="a stage is named twice"):
        TrainingSpec(aux_weight=1.0, aux_stages=["grasp", "grasp"])

    env = make_env("tasks/examples/reach.yaml")
    try:
        with pytest.raises(TrainingConfigError, match=r"aux_stages: 'grsp' not a stage of reach\.yaml \(stages: "):
            check_fits(TrainingSpec(aux_weight=1.0, aux_stages=["grsp"]), env, "reach.yaml")
        check_fits(TrainingSpec(aux_weight=1.0, aux_stages=list(env.unwrapped.stage_names[:1])), env, "reach.yaml")
        check_fits(TrainingSpec(aux_weight=1.0, network={"estimator": "separate"}), env, "reach.yaml")  # it has depth
    finally:
        env.close()
    env = make_env("gym:Pendulum-v1")
    try:
        with pytest.raises(TrainingConfigError, match="it has no stages: it needs a task file"):
            check_fits(TrainingSpec(aux_weight=1.0, aux_stages=["grasp"]), env, "gym:Pendulum-v1")
        with pytest.raises(TrainingConfigError, match="gym:Pendulum-v1's observation has no depth image to read"):
            check_fits(TrainingSpec(aux_weight=1.0, network={"estimator": "separate"}), env, "gym:Pendulum-v1")
    finally:
        env.close()


def test_aux_lr_gives_the_estimate_a_rate_of_its_own_and_without_it_the_optimizer_is_as_before():
    separate = {"estimator": "separate"}
    plain = _learner(network=separate)
    assert len(plain.optimizer.param_groups) == 3  # the groups that checkpoints from before aux_lr hold
    own = _learner(network=separate, aux_lr=1e-2)
    group = own.optimizer.param_groups[3]
    estimate = list(own.net.policy.estimator.parameters()) + list(own.net.policy.estimator_encoder.parameters())
    assert group["lr"] == 1e-2 and {id(p) for p in group["params"]} == {id(p) for p in estimate}
    encoder = {id(p) for p in own.optimizer.param_groups[2]["params"]}
    assert encoder == {id(p) for p in own.net.policy.encoder.parameters()}
    with pytest.raises(ValueError, match="aux_lr needs aux_weight > 0"):
        TrainingSpec(aux_lr=1e-3)


def test_the_separate_estimators_latent_is_layer_normalised():
    learner = _learner(network={"estimator": "separate"})
    encoder = learner.net.policy.estimator_encoder.depth["depth"]
    assert encoder.norm is not None and learner.net.policy.encoder.depth["depth"].norm is None
    latent = encoder(to_tensors(_square_batch()[0])["obs"]["depth"])
    assert latent.min() >= -1 and latent.max() <= 1 and (latent < 0).any()  # tanh, not ReLU
