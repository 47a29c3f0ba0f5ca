"""The Fig. 4 network's shapes and size, and the `training:` section's schema and overrides."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import torch

from locoman.rl.networks import ActorCritic, count_parameters
from locoman.spec.training import (
    NetworkSpec,
    TrainingConfigError,
    TrainingSpec,
    apply_overrides,
    validate_training,
)

FIG4 = {"depth": (64, 64), "proprio": (47,), "stage": (7,)}


def _fig4_obs(rows: int) -> dict[str, torch.Tensor]:
    return {
        "depth": torch.rand(rows, 64, 64),
        "proprio": torch.randn(rows, 47),
        "stage": torch.nn.functional.one_hot(torch.arange(rows) % 7, 7).float(),
    }


@pytest.mark.parametrize("stride, encoder_parameters", [(1, (1.55e6, 1.65e6)), (4, (0.09e6, 0.12e6))])
def test_fig4_network_shapes_and_the_papers_parameter_count(stride, encoder_parameters):
    net = ActorCritic(FIG4, action_dim=9, atoms=51, spec=NetworkSpec(conv_stride=stride))
    encoder = net.policy.encoder
    low, high = encoder_parameters
    assert low < count_parameters(encoder) < high  # paper Table 1: ~1.6 M for the depth network (stride 1)
    assert encoder.out_features == 64 + 47 + 7  # latent + proprio + stage one-hot
    obs = _fig4_obs(5)
    action = net.policy(obs)
    assert action.shape == (5, 9) and torch.all(action.abs() <= 1)  # tanh output
    logits = net.critic(encoder(obs), action)
    assert logits.shape == (5, 51)
    hidden = [m.out_features for m in net.policy.head if isinstance(m, torch.nn.Linear)]
    assert hidden == [512, 512, 256, 9]  # Fig. 4's MLP 512-512-256


def test_policy_starts_unsaturated():
    net = ActorCritic({"obs": (3,)}, 2, 51, NetworkSpec())
    action = net.policy({"obs": 10 * torch.randn(256, 3)})
    assert action.abs().max() < 0.1  # near-zero last layer: tanh has its full gradient at the start


def test_vector_dict_observations_use_the_mlp():
    net = ActorCritic({"proprio": (47,), "stage": (3,)}, 4, 51, NetworkSpec())
    assert not net.policy.encoder.images
    assert net.policy({"proprio": torch.zeros(2, 47), "stage": torch.zeros(2, 3)}).shape == (2, 4)


def test_defaults_are_acmes_d4pg_with_the_measured_exceptions():
    spec = TrainingSpec()
    assert (spec.algorithm, spec.discount, spec.n_step, spec.batch_size, spec.atoms, spec.sigma, spec.min_replay) == (
        "d4pg",
        0.99,
        5,
        256,
        51,
        0.3,
        1000,
    )
    assert spec.support() == (-150.0, 150.0)  # Acme's support
    assert spec.eval_period == 30  # the paper evaluates every 30 learner steps
    assert (spec.replay.alpha, spec.replay.beta0) == (0.6, 0.4)
    assert (spec.replay.fsm.p_final, spec.replay.fsm.base, spec.replay.fsm.scale) == (1.0, 0.3, 2.0)


def test_support_derived_from_reward_bounds():
    spec = TrainingSpec(reward_bounds=(-16.27, 0.0), reward_scale=0.1, discount=0.99)
    low, high = spec.support()
    assert low == pytest.approx(-162.7) and high == 0.0
    assert TrainingSpec(v_min=-170, v_max=5, reward_bounds=(-1, 1)).support() == (-170, 5)  # explicit wins


@pytest.mark.parametrize(
    "override, message",
    [
        ("replay.prority=td", "did you mean 'replay.priority'?"),
        ("n_stpe=3", "did you mean 'n_step'?"),
        ("replay.priority=per", "replay.priority"),
        ("tau=nan", "finite"),
        ("discount=1.5", "discount"),
        ("v_min=10", "both v_min and v_max"),
        ("midway_init.p_min=0.9", "must not exceed p0"),
        ("batch_size", "expected key=value"),
    ],
)
def test_bad_overrides_are_one_line_errors(override, message):
    with pytest.raises(TrainingConfigError) as error:
        apply_overrides(TrainingSpec(), [override])
    assert message in str(error.value) and "\n" not in str(error.value)


def test_overrides_set_nested_values_with_yaml_types():
    spec = apply_overrides(
        TrainingSpec(),
        [
            "replay.priority=fsm",
            "replay.fsm.rate=1",
            "network.critic_layers=[64, 64]",
            "actors=3",
            "v_min=-10",
            "v_max=10",
            "checkpoint_replay=false",
        ],
    )
    assert spec.replay.priority == "fsm" and spec.replay.fsm.rate == 1.0
    assert spec.network.critic_layers == [64, 64] and spec.actors == 3 and spec.checkpoint_replay is False


def test_unknown_keys_in_a_training_section_are_errors():
    with pytest.raises(TrainingConfigError, match=r"replay\.sizee"):
        validate_training({"replay": {"sizee": 10}})


def test_midway_init_probability_decays_with_learner_steps():
    schedule = TrainingSpec(midway_init={"p0": 0.5, "decay_steps": 2000, "p_min": 0.1}).midway_init
    assert [schedule.probability(step) for step in (0, 1000, 2000, 5000)] == pytest.approx([0.5, 0.3, 0.1, 0.1])


def _descriptions_missing(schema: dict) -> list[str]:
    missing = []
    for name, definition in [("", schema), *schema.get("$defs", {}).items()]:
        for field, body in definition.get("properties", {}).items():
            if "description" not in body:
                missing.append(f"{name}.{field}")
    return missing


def test_every_field_is_described_in_the_json_schema():
    schema = TrainingSpec.model_json_schema()
    assert _descriptions_missing(schema) == []
    assert schema["additionalProperties"] is False
    json.dumps(schema)


def test_the_training_spec_imports_no_torch():
    code = "import sys, locoman.spec.training; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
