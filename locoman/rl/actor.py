"""Actors (Algorithm 1, actor lines 1-7) and the deterministic evaluation of a policy.

An `ActorLoop` explores with a = pi_theta(s) + sigma N(0, 1) (clipped to [-1, 1]), builds N-step
transitions with their eq. 6 input `distance_to_goal`, and reports finished episodes. It runs in
its own process (`actor_process`, K of them), in a Ray actor (`locoman.rl.ray_actors.RayActor`,
`--backend ray`) or inside the learner (`actors: 0`).

Rate limiting: before each environment step an actor process takes a permit from `SharedCounters`
(a Ray actor is granted its permits with each call); the learner grants permits so that inserts
never run more than a small buffer ahead of `learner_steps * batch / samples_per_insert`, whatever
the speed of the machine.
"""

from __future__ import annotations

import math
import os
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from locoman.rl.envs import ActionScaler, as_dict, episode_success, is_task_file, make_env
from locoman.rl.replay import NStepBuilder, Transition
from locoman.spec.training import TrainingSpec


@dataclass
class Episode:
    actor: int
    episode_return: float  # unscaled
    length: int
    success: bool | None


class RateLimit:
    """Permits for environment steps: min_replay + learner_steps * batch / spi + buffer."""

    def __init__(self, spec: TrainingSpec, actors: int):
        self.min_replay = spec.min_replay
        self.inserts_per_step = spec.batch_size / spec.samples_per_insert
        # Transitions lag env steps by up to n_step - 1 per actor; a larger buffer cannot deadlock.
        self.buffer = max(1, actors) * spec.n_step + math.ceil(self.inserts_per_step) + 1

    def env_steps_allowed(self, learner_steps: int) -> int:
        return self.min_replay + math.ceil(learner_steps * self.inserts_per_step) + self.buffer

    def learner_may_step(self, learner_steps: int, inserted: int) -> bool:
        return inserted >= self.min_replay and learner_steps * self.inserts_per_step <= inserted - self.min_replay


class ActorLoop:
    """One exploring actor: its environment, its policy copy, its N-step builder."""

    def __init__(self, target: str, spec: TrainingSpec, actor_id: int, seed: int, policy, env=None):
        import torch

        self.spec, self.actor_id, self.policy = spec, actor_id, policy
        self.env = env if env is not None else make_env(target)
        self.scaler = ActionScaler(self.env.action_space.low, self.env.action_space.high)
        self.midway_stages = is_task_file(target) and _has_midway_stages(self.env)
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.builder = NStepBuilder(spec.n_step, spec.discount, spec.reward_scale)
        self.obs: dict[str, np.ndarray] | None = None
        self.episode_return, self.length = 0.0, 0
        self.reset_count = 0
        self._torch = torch

    def reset(self, learner_steps: int) -> None:
        options: dict[str, Any] | None = None
        # Paper §4.2: start at a recorded stable mid-way stage with a probability that decays.
        if self.midway_stages and self.rng.random() < self.spec.midway_init.probability(learner_steps):
            options = {"midway_init": True}
        elif focus := self._focus_case():
            options = {"randomize": focus}  # a rare hard case, more often
        seed = self.seed if self.reset_count == 0 else None  # seed once; the env's RNG goes on from there
        obs, info = self.env.reset(seed=seed, options=options)
        self.reset_count += 1
        self.obs = self._with_privileged(as_dict(obs), info)
        self.builder.reset(self.obs)
        self.episode_return, self.length = 0.0, 0

    def _focus_case(self) -> dict[str, Any] | None:
        """The ranges of the focus case this whole episode draws (one draw picks it), or None."""
        cases = self.spec.focus.active()
        if not cases:
            return None
        draw, below = self.rng.random(), 0.0
        for _, case in cases:
            below += case.probability
            if draw < below:
                return case.randomize
        return None

    def _with_privileged(self, obs: dict[str, np.ndarray], info: dict) -> dict[str, np.ndarray]:
        """The observation as stored in the replay: with info['privileged'] when the auxiliary loss (and
        the asymmetric critic, which needs it) is on."""
        if self.spec.aux_weight > 0 and "privileged" in info:
            obs["privileged"] = np.asarray(info["privileged"], dtype=np.float32)
        return obs

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        torch = self._torch
        with torch.no_grad():
            batch = {key: torch.from_numpy(value)[None] for key, value in obs.items()}
            action = self.policy(batch)[0].numpy().astype(np.float64)
        noise = np.asarray(self.spec.sigma) * self.rng.standard_normal(action.shape)  # actor line 3
        return np.clip(action + noise, -1.0, 1.0).astype(np.float32)

    def step(self, learner_steps: int) -> tuple[list[Transition], Episode | None]:
        if self.obs is None:
            self.reset(learner_steps)
        assert self.obs is not None
        action = self.act(self.obs)
        next_obs, reward, terminated, truncated, info = self.env.step(self.scaler(action))  # actor line 4
        next_obs = self._with_privileged(as_dict(next_obs), info)
        if self.spec.replay.priority == "fsm" and "distance_to_goal" not in info:
            raise RuntimeError("replay.priority 'fsm' needs info['distance_to_goal'] from the environment (eq. 6)")
        distance = float(info.get("distance_to_goal", 0.0))  # actor line 5: eq. 6 is applied by the replay
        transitions = self.builder.step(action, float(reward), next_obs, bool(terminated), bool(truncated), distance)
        self.episode_return += float(reward)
        self.length += 1
        self.obs = next_obs
        episode = None
        if terminated or truncated:
            episode = Episode(self.actor_id, self.episode_return, self.length, episode_success(info))
            self.obs = None
        return transitions, episode

    def close(self) -> None:
        self.env.close()


def aux_size(env, spec: TrainingSpec) -> int:
    """Length of the privileged state the policy estimates (0 without the auxiliary loss)."""
    return int(getattr(env.unwrapped, "privileged_size", 0)) if spec.aux_weight > 0 else 0


def aux_stages(env, spec: TrainingSpec) -> list[int]:
    """The stage one-hot indices of `spec.aux_stages` in a task environment ([]: every stage); the
    names were checked against it by `check_fits` before training starts."""
    if not spec.aux_stages or aux_size(env, spec) == 0:
        return []
    names = list(env.unwrapped.stage_names)
    return [names.index(name) for name in spec.aux_stages]


def stage_alphas(env, spec: TrainingSpec) -> list[float] | None:
    """TD3+BC's alpha for each stage one-hot index of a task environment: `residual_alpha_stages`
    where it names the stage, else `residual_alpha`; None without per-stage values (the names were
    checked by `check_fits`)."""
    if not spec.residual_alpha_stages or spec.residual_alpha is None:
        return None
    return [spec.residual_alpha_stages.get(name, spec.residual_alpha) for name in env.unwrapped.stage_names]


def _has_midway_stages(env) -> bool:
    """Whether a task environment has stages marked `midway_init` (its reset accepts the option)."""
    task = getattr(env.unwrapped, "spec_task", None)
    return task is not None and any(stage.midway_init for stage in task.stage_graph().stages)


@dataclass
class SharedCounters:
    """Counters shared by the learner and the actor processes (multiprocessing Values)."""

    env_steps: Any  # permits taken (environment steps started) by all actors
    learner_steps: Any
    weights_version: Any
    stop: Any  # Event
    permits: Any  # per actor: permits taken by its current process (returned if it dies)
    weights_step: Any = None  # learner step of the weights last pushed

    def take_permit(self, limit: RateLimit, total_steps: int, actor_id: int) -> bool | None:
        """True: step now; None: wait; False: the step budget is used up."""
        with self.env_steps.get_lock():
            if self.env_steps.value >= total_steps:
                return False
            if self.env_steps.value >= limit.env_steps_allowed(self.learner_steps.value):
                return None
            self.env_steps.value += 1
            self.permits[actor_id] += 1
            return True


def actor_process(
    target: str,
    spec_json: str,
    actor_id: int,
    seed: int,
    actors: int,
    total_steps: int,
    counters: SharedCounters,
    weights,
    weights_lock,
    connection,
) -> None:
    """Entry point of one actor process: steps its environment and sends transitions to the learner."""
    import torch

    spec = _child_spec(spec_json)
    try:
        env, policy = env_and_policy(target, spec)
        flat = torch.frombuffer(weights, dtype=torch.float32)
        version = -1
        loop = ActorLoop(target, spec, actor_id, seed, policy, env=env)
        limit = RateLimit(spec, actors)
        parent = os.getppid()
        while not counters.stop.is_set():
            if os.getppid() != parent:  # the learner was killed (kill -9): do not linger as an orphan
                return
            if counters.weights_version.value != version:  # actor line 1: the latest pushed weights
                with weights_lock:
                    version = counters.weights_version.value
                    torch.nn.utils.vector_to_parameters(flat.clone(), policy.parameters())
            permit = counters.take_permit(limit, total_steps, actor_id)
            if permit is None:
                time.sleep(0.0005)
                continue
            if permit is False:
                break
            transitions, episode = loop.step(counters.learner_steps.value)
            connection.send(("data", transitions, episode))
        connection.send(("done", actor_id))
    except BaseException as error:  # noqa: BLE001 - report, then die: the learner restarts the actor
        _report_and_exit(connection, error)


def _child_spec(spec_json: str) -> TrainingSpec:
    """A child process's start: Ctrl-C reaches the whole group (the learner stops us), one torch thread."""
    import signal

    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)
    return TrainingSpec.model_validate_json(spec_json)


def env_and_policy(target: str, spec: TrainingSpec):
    """A child process's environment and its policy copy (weights arrive through shared memory)."""
    from locoman.rl.envs import observation_layout
    from locoman.rl.networks import Policy

    env = make_env(target)
    layout, action_dim = observation_layout(env.observation_space), env.action_space.shape[0]
    policy = Policy(layout, action_dim, spec.network, aux_size(env, spec), aux_stages(env, spec))
    return env, policy


def _report_and_exit(connection, error: BaseException) -> None:
    """Send the error's first line and traceback to the learner, then die (it restarts us)."""
    try:
        line = f"{type(error).__name__}: {error}".splitlines()[0]
        connection.send(("error", line, traceback.format_exc()))
    except Exception:  # noqa: BLE001 - a learner that is gone hears nothing either way
        pass
    raise SystemExit(1) from None


def evaluate(policy, env, episodes: int, seed: int, stop: Any = None) -> dict[str, Any] | None:
    """Deterministic returns of `policy` (no noise) on `episodes` episodes seeded seed, seed+1, ...

    `stop`: an Event; when it is set between two episodes, the evaluation ends and returns None.
    """
    import torch

    scaler = ActionScaler(env.action_space.low, env.action_space.high)
    returns, successes, falls = [], [], []
    for episode in range(episodes):
        if stop is not None and stop.is_set():
            return None
        obs, _ = env.reset(seed=seed + episode)
        done, total, info = False, 0.0, {}
        while not done:
            with torch.no_grad():
                batch = {key: torch.from_numpy(value)[None] for key, value in as_dict(obs).items()}
                action = policy(batch)[0].numpy()
            obs, reward, terminated, truncated, info = env.step(scaler(action))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
        successes.append(episode_success(info))
        falls.append("fall" in str(info.get("failure_reason") or "") or "fell" in str(info.get("failure_reason") or ""))
    known = [s for s in successes if s is not None]
    return {
        "mean_return": float(np.mean(returns)),
        "success_rate": float(np.mean(known)) if known else None,
        "fall_rate": float(np.mean(falls)),
        "returns": returns,
    }


def evaluator_process(
    target: str, spec_json: str, seed: int, last_step: int, counters: SharedCounters, weights, weights_lock, connection
) -> None:
    """Entry point of the evaluator: once `eval_period` learner steps have passed since the weights
    it last evaluated, it takes the newest pushed weights, runs `eval_episodes` deterministic
    episodes and sends ("eval", learner step of the weights, result, weight vector)."""
    import torch

    spec = _child_spec(spec_json)
    try:
        env, policy = env_and_policy(target, spec)
        policy.eval()
        flat = torch.frombuffer(weights, dtype=torch.float32)
        parent = os.getppid()
        while not counters.stop.is_set():
            if os.getppid() != parent:
                return
            if counters.weights_step.value < last_step + spec.eval_period:
                time.sleep(0.05)
                continue
            with weights_lock:
                step = int(counters.weights_step.value)
                vector = flat.clone()
            torch.nn.utils.vector_to_parameters(vector, policy.parameters())
            result = evaluate(policy, env, spec.eval_episodes, seed, stop=counters.stop)
            if result is None:  # stopped in the middle
                return
            connection.send(("eval", step, result, vector.numpy()))
            last_step = step
    except BaseException as error:  # noqa: BLE001 - report, then die: the learner restarts the evaluator
        _report_and_exit(connection, error)
