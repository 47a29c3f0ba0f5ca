"""Plugins through entry points: the example package examples/plugin, really installed (pip
--target) and seen by every command in fresh processes, and the failures a plugin author meets.

Everything runs in subprocesses: a loaded plugin stays registered for the process's life.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from locoman.paths import PROJECT_ROOT

PLUGIN = PROJECT_ROOT / "examples" / "plugin"
WAVE = PLUGIN / "tasks" / "wave.yaml"
LOCOMAN = [sys.executable, "-m", "locoman"]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The example plugin installed (with its entry points) into a folder put on PYTHONPATH."""
    target = tmp_path_factory.mktemp("site")
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps",
         "--no-build-isolation", "--target", str(target), str(PLUGIN)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    shutil.rmtree(PLUGIN / "build", ignore_errors=True)  # setuptools' in-tree build folder
    for info in PLUGIN.glob("src/*.egg-info"):
        shutil.rmtree(info, ignore_errors=True)
    return target


def run(args: list[str], *paths: Path, env: dict[str, str] | None = None, timeout: float = 300):
    environ = {key: value for key, value in os.environ.items() if key != "LOCOMAN_NO_PLUGINS"}
    environ.update(PYTHONPATH=os.pathsep.join(str(p) for p in paths), **(env or {}))
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=environ, cwd=PROJECT_ROOT)


def fake_distribution(root: Path, name: str, entry_points: dict[str, dict[str, str]], modules: dict[str, str]) -> Path:
    """A minimal installed distribution (a .dist-info with entry_points.txt) and its modules."""
    root.mkdir(parents=True, exist_ok=True)
    info = root / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    lines = []
    for group, points in entry_points.items():
        lines.append(f"[{group}]")
        lines += [f"{key} = {value}" for key, value in points.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for filename, source in modules.items():
        (root / filename).parent.mkdir(parents=True, exist_ok=True)
        (root / filename).write_text(textwrap.dedent(source))
    return root


def test_plugins_lists_what_the_example_adds(installed):
    done = run([*LOCOMAN, "plugins", "--json"], installed)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    added = {p["group"]: p["added"] for p in report["plugins"] if p["name"] == "wave"}
    assert added["locoman.language"] == {"stage types": ["wave"], "predicates": ["hand_above"]}
    assert added["locoman.execution"] == {"stage programs": ["wave"], "predicate functions": ["hand_above"]}
    assert all(p["distribution"] == "locoman-wave 0.1.0" for p in report["plugins"] if p["name"] == "wave")


def test_validate_schema_and_graph_see_the_plugin_without_torch_or_mujoco(installed, tmp_path):
    svg = tmp_path / "wave.svg"
    script = f"""
        import sys
        from locoman.cli import main
        for args in (["validate", {str(WAVE)!r}], ["graph", {str(WAVE)!r}, "-o", {str(svg)!r}],
                     ["schema", "-o", {str(tmp_path / "schema.json")!r}]):
            try:
                main(args, standalone_mode=False)
            except SystemExit as stop:
                assert stop.code in (0, None), (args, stop.code)
        heavy = sorted(m for m in ("torch", "mujoco", "placo", "numpy") if m in sys.modules)
        print("heavy:", heavy)
    """
    done = run([sys.executable, "-c", textwrap.dedent(script)], installed)
    assert done.returncode == 0, done.stderr
    assert "ok: task 'wave', 1 stage" in done.stdout
    assert "heavy: []" in done.stdout  # the language half and locoman's own stay light
    assert "wave" in svg.read_text()
    schema = json.loads((tmp_path / "schema.json").read_text())
    text = json.dumps(schema)
    assert '"wave"' in text and "hand_above" in text


def test_without_the_plugin_its_names_are_unknown():
    done = run([*LOCOMAN, "validate", str(WAVE)], env={"LOCOMAN_NO_PLUGINS": "1"})
    assert done.returncode == 1
    assert "unknown type 'wave'" in done.stdout and "unknown key 'hand_above'" in done.stdout


PHYSICS = """
import json, sys
import numpy as np
from locoman.env.episode import TaskRunner
from locoman.spec.check import load_task

heights, lateral = [], []
def tick(runner):
    hand = runner.signals.in_start_frame(runner.signals.frame_pose("right_hand")[:3, 3])
    heights.append(float(hand[2])), lateral.append(float(hand[1]))

runner = TaskRunner(load_task(sys.argv[1]), on_tick=tick)
result = runner.run_episode(3)
waving = np.array(lateral)[np.array(heights) > 1.15]
print(json.dumps({"success": bool(result.success), "reason": result.terminated_reason, "top": max(heights),
                  "sweep": float(np.ptp(waving)) if waving.size else 0.0,
                  "tilt_deg": float(np.degrees(runner.sim.state().tilt))}))
"""


@pytest.mark.slow
def test_the_plugin_stage_raises_the_hand_and_waves_it_in_physics(installed):
    done = run([sys.executable, "-c", PHYSICS, str(WAVE)], installed)
    assert done.returncode == 0, done.stderr[-3000:]
    outcome = json.loads(done.stdout.strip().splitlines()[-1])
    assert outcome["success"], outcome
    assert outcome["top"] >= 1.2  # the hand is above the shoulder (the file asks for 1.25 m)
    assert outcome["sweep"] >= 0.12  # it sweeps sideways: ±8 cm asked, while above 1.15 m
    assert outcome["tilt_deg"] < 10


@pytest.mark.slow
def test_run_gym_and_train_execute_the_plugin_task(installed, tmp_path):
    ran = run([*LOCOMAN, "run", str(WAVE), "--episodes", "2", "--json"], installed)
    assert ran.returncode == 0, ran.stderr
    assert json.loads(ran.stdout)["success_rate"] == 1.0
    script = f"""
        import gymnasium, numpy as np
        import locoman.env
        env = gymnasium.make("locoman/Task-v0", task={str(WAVE)!r})
        obs, _ = env.reset(seed=1)
        _, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
        print(terminated, info["success"])
    """
    stepped = run([sys.executable, "-c", textwrap.dedent(script)], installed)
    assert stepped.returncode == 0, stepped.stderr[-3000:]
    assert stepped.stdout.split()[-2:] == ["True", "True"]
    config = ["min_replay=2", "batch_size=2", "samples_per_insert=1", "eval_episodes=1", "network.conv_stride=4"]
    trained = run(
        [*LOCOMAN, "train", str(WAVE), "--steps", "4", "--actors", "0", "--out", str(tmp_path / "run"),
         *[arg for c in config for arg in ("--config", c)]],
        installed, env={"LOCOMAN_CACHE": str(tmp_path / "cache")},
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr[-3000:]
    assert json.loads(trained.stdout.strip().splitlines()[-1])["env_steps"] >= 4


def test_a_language_half_without_its_execution_half_validates_but_does_not_run(installed, tmp_path):
    only_language = fake_distribution(
        tmp_path / "site", "wave-language-only", {"locoman.language": {"wave": "locoman_wave.language"}}, {}
    )
    shutil.copytree(installed / "locoman_wave", only_language / "locoman_wave")
    assert run([*LOCOMAN, "validate", str(WAVE)], only_language).returncode == 0
    done = run([*LOCOMAN, "run", str(WAVE), "--episodes", "1"], only_language)
    assert done.returncode == 1
    assert "stage type 'wave'" in done.stderr and "predicate 'hand_above'" in done.stderr
    assert "cannot be executed" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    "source, cause",
    [
        ("import not_a_module\n", "ModuleNotFoundError: No module named 'not_a_module'"),
        (
            "from typing import Literal\nfrom locoman.spec.stages import StageType, register_stage_type\n"
            "@register_stage_type\nclass Walk(StageType):\n    type: Literal['walk']\n",
            "RegistryError: stage type 'walk' is already registered",
        ),
    ],
)
def test_a_broken_plugin_is_one_line_naming_it_and_can_be_switched_off(tmp_path, source, cause):
    site = fake_distribution(
        tmp_path / "site",
        "broken-plugin",
        {"locoman.language": {"broken": "broken_plugin"}},
        {"broken_plugin.py": source},
    )
    done = run([*LOCOMAN, "validate", "examples/reach"], site)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert "plugin 'broken' (locoman.language = broken_plugin, from broken-plugin 0.1) failed to load" in line
    assert cause in line and "LOCOMAN_NO_PLUGINS=1" in line
    off = run([*LOCOMAN, "validate", "examples/reach"], site, env={"LOCOMAN_NO_PLUGINS": "1"})
    assert off.returncode == 0, off.stderr


def test_a_plugin_robot_folder_is_on_the_search_path(tmp_path):
    robots = tmp_path / "robots"
    shutil.copytree(PROJECT_ROOT / "robots" / "bhr10", robots / "bhr10_twin")
    yaml = robots / "bhr10_twin" / "robot.yaml"
    yaml.write_text(yaml.read_text().replace("name: bhr10\n", "name: bhr10_twin\n", 1))
    site = fake_distribution(
        tmp_path / "site", "twin-robot", {"locoman.robots": {"twin": "twin_robot:folder"}},
        {"twin_robot.py": f"def folder():\n    return {str(robots)!r}\n"},
    )  # fmt: skip
    done = run([*LOCOMAN, "robot", "info", "bhr10_twin", "--json"], site)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["name"] == "bhr10_twin"
    listed = json.loads(run([*LOCOMAN, "plugins", "--json"], site).stdout)
    assert str(robots) in listed["robot_search_path"]
    missing = fake_distribution(
        tmp_path / "site2", "gone-robot", {"locoman.robots": {"gone": "gone_robot:FOLDER"}},
        {"gone_robot.py": "FOLDER = '/no/such/folder'\n"},
    )  # fmt: skip
    done = run([*LOCOMAN, "robot", "info", "bhr10"], missing)
    assert done.returncode == 2 and "robot folder /no/such/folder does not exist" in done.stderr


EXTRAS_LANGUAGE = """
from locoman.spec.base import HandRef
from locoman.spec.observation import register_proprio_term
from locoman.spec.rewards import RewardTerm, register_reward_term

@register_reward_term("hand_height", unit="m", bounds=(0.0, 2.0))
class HandHeight(RewardTerm):
    '''The hand's height above the floor when the stage ends.'''
    effector: HandRef

register_proprio_term("right_hand_height", 1, "m", "the right hand's height above the floor")
"""

EXTRAS_EXECUTION = """
import numpy as np
from locoman.env.proprio import proprio
from locoman.env.signals import reward

@reward("hand_height")
def hand_height(params, signals, outcome):
    return float(signals.frame_pose(params.effector)[2, 3])

@proprio("right_hand_height")
def right_hand_height(signals):
    return np.array([signals.frame_pose("right_hand")[2, 3]])
"""


@pytest.mark.slow
def test_a_plugin_reward_term_and_proprio_term_reach_the_environment(installed, tmp_path):
    extras = fake_distribution(
        tmp_path / "site", "wave-extras",
        {"locoman.language": {"extras": "wave_extras.language"}, "locoman.execution": {"extras": "wave_extras.execution"}},
        {"wave_extras/__init__.py": "", "wave_extras/language.py": EXTRAS_LANGUAGE,
         "wave_extras/execution.py": EXTRAS_EXECUTION},
    )  # fmt: skip
    task = tmp_path / "wave_rewarded.yaml"
    text = WAVE.read_text().replace("failure: fallen", "failure: fallen\nobservation: {proprio: [right_hand_height]}")
    task.write_text(
        text.replace("    terminal: true", "    reward: {hand_height: {effector: right_hand}}\n    terminal: true")
    )
    script = f"""
        import gymnasium, numpy as np
        import locoman.env
        env = gymnasium.make("locoman/Task-v0", task={str(task)!r}, randomize=False)
        obs, _ = env.reset(seed=0)
        _, reward, terminated, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
        print(obs["proprio"].shape, round(float(obs["proprio"][0]), 3), round(float(reward), 3), info["success"])
    """
    done = run([sys.executable, "-c", textwrap.dedent(script)], installed, extras)
    assert done.returncode == 0, done.stderr[-3000:]
    shape, start_height, reward, success = done.stdout.strip().splitlines()[-1].rsplit(" ", 3)
    assert shape == "(1,)" and 0.6 < float(start_height) < 0.8  # the hand hangs by the hip at the start (0.67 m)
    assert 1.2 <= float(reward) <= 1.3 and success == "True"  # the stage ended with the hand at ~1.25 m
