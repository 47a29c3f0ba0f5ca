"""Where the actors explore: a per-index noise std, and focus episodes on a rare hard case."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch

import locoman.env
from locoman.paths import PROJECT_ROOT
from locoman.rl.actor import ActorLoop
from locoman.rl.envs import check_fits
from locoman.spec.training import TrainingConfigError, TrainingSpec, apply_overrides

BOX = PROJECT_ROOT / "tasks" / "load_carrying.yaml"
NARROW = {"scene.box.size": {"offset": [[-0.1, -0.1, -0.1], [0.1, -0.06, 0.1]]}}  # 0.10-0.14 m across the palms
WIDE = {"scene.box.size": {"offset": [[-0.1, 0.06, -0.1], [0.1, 0.1, 0.1]]}}  # 0.26-0.30 m


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LOCOMAN_CACHE", str(tmp_path / "cache"))


class _Still(gymnasium.Env):
    """Three action indices, a constant observation: only the actor's noise moves the action."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, False, False, {}


def _zero_policy(batch):
    return torch.zeros(1, 3)


def test_a_per_index_sigma_explores_each_index_by_its_own_std():
    spec = apply_overrides(TrainingSpec(), ["sigma=[0.0,0.1,0.4]"])
    loop = ActorLoop("gym:Still", spec, 0, seed=3, policy=_zero_policy, env=_Still())
    actions = np.array([loop.act({"obs": np.zeros(2, np.float32)}) for _ in range(4000)])
    assert np.all(actions[:, 0] == 0.0)  # std 0: the policy's action, untouched
    assert np.std(actions[:, 1]) == pytest.approx(0.1, rel=0.06)
    assert np.std(actions[:, 2]) == pytest.approx(0.4 * 0.97, rel=0.06)  # a little clipped at +-1
    check_fits(spec, _Still(), "gym:Still")
    with pytest.raises(TrainingConfigError, match="sigma lists 2 values for gym:Still's action of 3"):
        check_fits(apply_overrides(TrainingSpec(), ["sigma=[0.3,0.3]"]), _Still(), "gym:Still")


def _box_size(env) -> list[float]:
    return list(env.unwrapped.runner.episode_task.scene["box"].size)


def _actor_box_widths(spec: TrainingSpec, env, seed: int, episodes: int) -> list[float]:
    """The box width across the palms of each of an actor's first whole episodes."""
    loop = ActorLoop(str(BOX), spec, 0, seed=seed, policy=_zero_policy, env=env)
    widths = []
    for _ in range(episodes):
        loop.reset(learner_steps=0)
        widths.append(_box_size(env)[1])
    return widths


def test_focus_ranges_draw_the_listed_parameter_there_and_every_other_one_as_without():
    env = locoman.env.make_env(BOX)
    for seed in (1, 2, 3):
        env.reset(seed=seed)
        plain = env.unwrapped.runner.episode_task
        env.reset(seed=seed, options={"randomize": NARROW})
        focused = env.unwrapped.runner.episode_task
        assert 0.10 <= focused.scene["box"].size[1] <= 0.14
        assert focused.scene["box"].mass == plain.scene["box"].mass  # the same draws, in the same order
        assert focused.scene["box"].position == plain.scene["box"].position
        assert focused.scene["table"].height == plain.scene["table"].height
    with pytest.raises(ValueError, match=r"'scene.table.height': focus range \[-0.05, 0\] is not inside the task's"):
        env.reset(seed=1, options={"randomize": {"scene.table.height": {"offset": [-0.05, 0.0]}}})
    with pytest.raises(ValueError, match="a midway_init start is not randomised"):
        env.reset(seed=1, options={"randomize": NARROW, "midway_init": True})


def test_an_actor_draws_its_share_of_focus_episodes_and_evaluation_does_not():
    env = locoman.env.make_env(BOX)
    spec = apply_overrides(TrainingSpec(), ["focus.probability=0.5", f"focus.randomize={NARROW}", "midway_init.p0=0"])
    check_fits(spec, env, str(BOX))
    widths = _actor_box_widths(spec, env, seed=5, episodes=16)
    narrow = sum(w <= 0.14 for w in widths)
    assert 4 <= narrow <= 15  # about half the episodes, and a task box of 0.10-0.14 m is only 20 % of them
    assert any(w > 0.14 for w in widths)
    always = apply_overrides(spec, ["focus.probability=1"])  # every whole episode: by chance 0.2^8
    loop = ActorLoop(str(BOX), always, 0, seed=6, policy=_zero_policy, env=env)
    for _ in range(8):
        loop.reset(learner_steps=0)
        assert 0.10 <= _box_size(env)[1] <= 0.14
    plain = apply_overrides(TrainingSpec(), ["midway_init.p0=0"])
    off = ActorLoop(str(BOX), plain, 0, seed=5, policy=_zero_policy, env=env)
    off.reset(learner_steps=0)
    actor_box = _box_size(env)
    env.reset(seed=5)  # the focus off: the actor's episodes are the task's, seed for seed
    assert _box_size(env) == actor_box
    with pytest.raises(TrainingConfigError, match=r"focus\.randomize: 'scene\.box\.colour' is not randomised"):
        check_fits(
            apply_overrides(
                TrainingSpec(), ["focus.probability=0.5", "focus.randomize={scene.box.colour: {offset: [0, 1]}}"]
            ),
            env,
            str(BOX),
        )


def test_focus_cases_each_draw_their_share_of_the_episodes():
    env = locoman.env.make_env(BOX)
    both_ends = apply_overrides(
        TrainingSpec(),
        [
            f"focus.cases=[{{probability: 0.45, randomize: {NARROW}}}, {{probability: 0.45, randomize: {WIDE}}}]",
            "midway_init.p0=0",
        ],
    )
    check_fits(both_ends, env, str(BOX))
    widths = _actor_box_widths(both_ends, env, seed=7, episodes=20)
    narrow, wide = sum(w <= 0.14 for w in widths), sum(w >= 0.26 for w in widths)
    assert narrow >= 4 and wide >= 4  # each about 9 of 20 (the task's own boxes: 4 of 20 at each end)
    assert narrow + wide >= 14  # together 90 % of the episodes and the plain draws' share of the ends
    outside = apply_overrides(
        both_ends, ["focus.cases=[{probability: 0.2, randomize: {scene.box.colour: {offset: [0, 1]}}}]"]
    )
    with pytest.raises(TrainingConfigError, match=r"focus\.cases\.0\.randomize: 'scene\.box\.colour' is not rand"):
        check_fits(outside, env, str(BOX))
