"""The Gymnasium environment of a task file: spaces, determinism, the default FSM, mid-way init."""

from __future__ import annotations

import numpy as np
import pytest

import locoman.env
from locoman.env.episode import TaskRunner
from locoman.paths import PROJECT_ROOT
from locoman.spec.check import load_task

TASKS = PROJECT_ROOT / "tasks"


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LOCOMAN_CACHE", str(tmp_path / "cache"))


def test_spaces_follow_the_task_file():
    env = locoman.env.make_env(TASKS / "door_opening.yaml")
    assert env.observation_space["depth"].shape == (64, 64)
    assert env.observation_space["proprio"].shape == (47,)
    task = env.spec_task
    assert env.observation_space["stage"].shape == (len(task.stages),)
    assert env.action_space.shape == (4,) and env.action_space.low.min() == -1.0
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert info["stage"] == "approach" and info["start_stage"] == "approach"
    main_path = [n for n in task.stages if n != "retry_handle"]  # the retry branch is off the main path
    assert info["distance_to_goal"] == len(main_path)  # stage steps left, the terminal one included
    assert obs["stage"][0] == 1.0 and obs["stage"].sum() == 1.0
    depth = obs["depth"]
    assert depth.max() <= 2.0 and (depth == 2.0).any() and (depth < 1.5).any()  # door seen, far masked as far


def test_gymnasium_make_and_check_env():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make("locoman/Task-v0", task=str(TASKS / "examples" / "reach.yaml"))
    check_env(env.unwrapped, skip_render_check=True)
    assert gym.spec("locoman/LoadCarrying-v0").kwargs["task"].endswith("load_carrying.yaml")


def test_zero_action_reproduces_the_default_fsm_run():
    task = load_task(TASKS / "examples" / "walk.yaml")
    env = locoman.env.make_env(task)
    env.reset(seed=5)
    seed = env.runner.seed
    rewards, infos, done = [], [], False
    while not done:
        _, reward, terminated, truncated, info = env.step(np.zeros(1))
        rewards.append(reward)
        infos.append(info)
        done = terminated or truncated
    direct = TaskRunner(task).run_episode(seed)
    assert [o.reward for o in direct.stages] == rewards
    assert infos[-1]["success"] is direct.success is True
    assert infos[-1]["sim_time_s"] == pytest.approx(direct.sim_time_s)
    assert infos[-1]["distance_to_goal"] == 0


def test_same_seed_same_episode():
    env = locoman.env.make_env(TASKS / "examples" / "reach.yaml")
    first = [env.reset(seed=11)[0]["proprio"], env.step(np.zeros(1))[0]["proprio"]]
    second = [env.reset(seed=11)[0]["proprio"], env.step(np.zeros(1))[0]["proprio"]]
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
    other = env.reset(seed=12)[0]["proprio"]
    assert not np.array_equal(first[0], other)


def test_fall_terminates_not_truncates(tmp_path):
    task = tmp_path / "shove.yaml"
    task.write_text((TASKS / "examples" / "stand.yaml").read_text().replace("[0.0, 80.0, 0.0]", "[0.0, 2000.0, 0.0]"))
    env = locoman.env.make_env(task)
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.zeros(1))
    assert terminated and not truncated
    assert info["fell"] and info["failure_reason"].startswith("fell in stage 'stand'") and info["success"] is False


def test_midway_init_starts_where_asked_and_the_robot_stands_there():
    env = locoman.env.make_env(TASKS / "door_opening.yaml")
    obs, info = env.reset(seed=1, options={"midway_init": "raise_hand"})
    assert info["stage"] == "raise_hand" and info["start_stage"] == "raise_hand"
    assert obs["stage"][env.stage_names.index("raise_hand")] == 1.0
    assert info["sim_time_s"] > 1.0  # it starts after the approach, not at t = 0
    runner = env.runner
    state = runner.sim.state()
    assert np.degrees(state.tilt) < 5.0 and state.base_position[2] > runner.start_height - 0.05
    _, _, terminated, _, info = env.step(np.zeros(4))  # the stage runs from there without a fall
    assert not (terminated and info["fell"])
    with pytest.raises(ValueError, match="no mid-way state for stage 'walk_through'"):
        env.reset(seed=1, options={"midway_init": "walk_through"})


def test_rewards_and_distance_follow_the_task_file(tmp_path):
    text = (
        (TASKS / "examples" / "walk.yaml")
        .read_text()
        .replace(
            "    done: {any: [{converged: 0.05}, {timeout: 25.0}]}\n    next: settle",
            "    done: {any: [{converged: 0.05}, {timeout: 25.0}]}\n"
            "    reward: {progress: {axis: x, weight: 2.0}, time: {weight: -0.5}}\n    next: settle",
        )
    )
    task = tmp_path / "walk.yaml"
    task.write_text(text)
    env = locoman.env.make_env(task, randomize=False)
    _, info = env.reset(seed=0)
    assert info["distance_to_goal"] == 2  # walk, then the terminal settle
    _, reward, _, _, info = env.step(np.zeros(1))
    terms = info["reward_terms"]
    assert set(terms) == {"progress", "time"}
    assert terms["progress"] == pytest.approx(2.0 * 2.2, abs=0.3)  # walked about 2.2 m
    assert terms["time"] < 0 and reward == pytest.approx(sum(terms.values()))
    assert info["distance_to_goal"] == 1 and info["stage"] == "settle"  # 0 only once the task is done


def test_an_action_moves_the_mapped_target_by_its_scale(tmp_path):
    from locoman.spec.actions import adjust_targets

    env = locoman.env.make_env(TASKS / "door_opening.yaml", randomize=False)
    env.reset(seed=0)
    seen = {}
    original = env.runner.run_stage

    def spy(action):
        seen["stage"] = adjust_targets(env.runner.episode_task.stages[env.runner.stage_name], action)
        return original(action)

    env.runner.run_stage = spy
    env.step(np.array([1.0, -1.0, 0.0, 0.0], np.float32))
    approach = env.spec_task.stages["approach"]
    assert approach.action["dx"].scale == 0.10 and approach.action["dy"].scale == 0.08  # dims 0 and 1
    assert seen["stage"].dx == pytest.approx(approach.dx + 0.10)
    assert seen["stage"].dy == pytest.approx(approach.dy - 0.08)


def test_async_vector_env():
    import gymnasium as gym

    path = str(TASKS / "examples" / "reach.yaml")
    envs = gym.vector.AsyncVectorEnv([lambda: locoman.env.make_env(path) for _ in range(2)])
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs["proprio"].shape == (2, 47) and obs["depth"].shape == (2, 64, 64)
        obs, rewards, terminated, _truncated, infos = envs.step(np.zeros((2, 1), np.float32))
        assert rewards.shape == (2,) and not terminated.any()
        assert list(infos["stage"]) == ["right", "right"]
    finally:
        envs.close()


def test_package_level_make_env_and_module_prefixed_id():
    import gymnasium as gym

    import locoman

    env = locoman.make_env(TASKS / "examples" / "stand.yaml")
    assert env.observation_space["proprio"].shape == (47,)
    door = gym.make("locoman.env:locoman/DoorOpening-v0")
    assert door.action_space.shape == (4,)
