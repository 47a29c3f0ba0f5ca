"""Replay of N-step transitions, sampled uniformly, by TD error (PER) or by FSM stage (eq. 6).

- `NStepBuilder` turns one actor's step stream into N-step transitions (Algorithm 1 line 6-7):
  R = sum_k gamma^k r_{t+k} over m <= N steps, bootstrap discount gamma^m, and 0 when the episode
  *terminated* inside the window. A *truncated* episode (time limit) still bootstraps from its last
  observation: truncation is not termination. At an episode end the shorter tails are flushed.
- `SumTree` holds one priority per slot and samples slots in proportion to it (Schaul et al.).
- `Replay` stores transitions in growing arrays (a 1 M capacity is not allocated up front) and
  samples them by the configured priority mode, with importance weights (N * P(i))^-beta / max.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from locoman.spec.training import ReplaySpec

Observation = dict[str, np.ndarray]


@dataclass
class Transition:
    obs: Observation
    action: np.ndarray
    reward: float  # N-step return, already scaled
    discount: float  # gamma^m, or 0 when the episode terminated within the m steps
    next_obs: Observation
    distance_to_goal: float  # `l` of the stage the transition ends in (eq. 6); 0 when unknown


class NStepBuilder:
    """N-step transitions from one actor's stream of steps."""

    def __init__(self, n_step: int, discount: float, reward_scale: float = 1.0):
        self.n_step, self.discount, self.reward_scale = n_step, discount, reward_scale
        self._window: deque[tuple[Observation, np.ndarray, float]] = deque()
        self._obs: Observation | None = None

    def reset(self, obs: Observation) -> None:
        self._window.clear()
        self._obs = obs

    def step(
        self,
        action: np.ndarray,
        reward: float,
        next_obs: Observation,
        terminated: bool,
        truncated: bool,
        distance_to_goal: float = 0.0,
    ) -> list[Transition]:
        assert self._obs is not None, "reset() first"
        self._window.append((self._obs, action, float(reward) * self.reward_scale))
        self._obs = next_obs
        out = []
        if len(self._window) == self.n_step:
            out.append(self._emit(next_obs, terminated, distance_to_goal))
        if terminated or truncated:  # flush the shorter tails; all end at this step
            while self._window:
                out.append(self._emit(next_obs, terminated, distance_to_goal))
            self._obs = None
        return out

    def _emit(self, next_obs: Observation, terminated: bool, distance: float) -> Transition:
        obs, action, _ = self._window[0]
        rewards = [reward for _, _, reward in self._window]
        ret = sum(self.discount**k * reward for k, reward in enumerate(rewards))
        bootstrap = 0.0 if terminated else self.discount ** len(rewards)
        self._window.popleft()
        return Transition(obs, action, ret, bootstrap, next_obs, float(distance))


class SumTree:
    """A binary tree whose leaves are priorities and whose nodes are sums; O(log n) sample/update."""

    def __init__(self, capacity: int):
        self.leaves = 1 << max(0, int(capacity - 1).bit_length())
        self.tree = np.zeros(2 * self.leaves, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, index: np.ndarray) -> np.ndarray:
        return self.tree[np.asarray(index) + self.leaves]

    def update(self, index: np.ndarray, priority: np.ndarray) -> None:
        node = np.asarray(index, dtype=np.int64) + self.leaves
        self.tree[node] = priority
        node = np.unique(node // 2)
        while node[0] >= 1:  # recompute the sums from the children: no drift
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]
            if node[0] == 1:
                break
            node = np.unique(node // 2)

    def find(self, mass: np.ndarray) -> np.ndarray:
        """The leaf where the cumulative priority reaches each `mass` in [0, total)."""
        mass = np.array(mass, dtype=np.float64)
        node = np.ones(mass.shape, dtype=np.int64)
        while node[0] < self.leaves:
            left = self.tree[2 * node]
            right = mass >= left
            mass = np.where(right, mass - left, mass)
            node = 2 * node + right
        return node - self.leaves


class Replay:
    """N-step transitions with uniform, `td` or `fsm` sampling."""

    def __init__(self, spec: ReplaySpec, seed: int = 0, initial: int = 4096):
        self.spec = spec
        self.capacity = spec.size
        self.rng = np.random.default_rng(seed)
        self.size = 0
        self.cursor = 0  # next slot to write (ring buffer)
        self.inserted = 0
        self._initial = min(initial, self.capacity)
        self.data: dict[str, np.ndarray] = {}
        self.tree = SumTree(self.capacity) if spec.priority != "uniform" else None
        self.max_priority = 1.0

    # -- storage ----------------------------------------------------------------------------------
    def _allocate(self, transition: Transition) -> None:
        fields = self._flatten(transition)
        self.data = {
            name: np.zeros((self._initial, *np.shape(v)), dtype=np.asarray(v).dtype) for name, v in fields.items()
        }

    @staticmethod
    def _flatten(transition: Transition) -> dict[str, Any]:
        fields: dict[str, Any] = {f"obs/{key}": value for key, value in transition.obs.items()}
        fields.update({f"next_obs/{key}": value for key, value in transition.next_obs.items()})
        fields["action"] = np.asarray(transition.action, dtype=np.float32)
        fields["reward"] = np.float32(transition.reward)
        fields["discount"] = np.float32(transition.discount)
        fields["distance_to_goal"] = np.float32(transition.distance_to_goal)
        return fields

    def _grow(self, needed: int) -> None:
        length = len(next(iter(self.data.values())))
        if needed <= length:
            return
        new_length = min(self.capacity, max(needed, 2 * length))
        for name, array in self.data.items():
            grown = np.zeros((new_length, *array.shape[1:]), dtype=array.dtype)
            grown[: len(array)] = array
            self.data[name] = grown

    def add(self, transitions: list[Transition]) -> None:
        for transition in transitions:
            if not self.data:
                self._allocate(transition)
            slot = self.cursor
            self._grow(slot + 1)
            for name, value in self._flatten(transition).items():
                self.data[name][slot] = value
            if self.tree is not None:
                self.tree.update(np.array([slot]), np.array([self._insert_priority(transition)]))
            self.cursor = (self.cursor + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)
            self.inserted += 1

    def _insert_priority(self, transition: Transition) -> float:
        if self.spec.priority == "fsm":
            return self.spec.fsm.priority(transition.distance_to_goal)  # eq. 6
        return self.max_priority  # td: new items at the max priority seen (Schaul et al.)

    def __len__(self) -> int:
        return self.size

    # -- sampling ---------------------------------------------------------------------------------
    def beta(self, learner_step: int) -> float:
        fraction = min(1.0, learner_step / self.spec.beta_steps)
        return self.spec.beta0 + (1.0 - self.spec.beta0) * fraction

    def sample(self, batch_size: int, learner_step: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
        """(indices, batch fields, importance weights) for `batch_size` transitions."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay")
        weights: np.ndarray
        if self.tree is None:
            index = self.rng.integers(0, self.size, size=batch_size)
            weights = np.ones(batch_size, dtype=np.float32)
        else:
            total = self.tree.total
            segment = total / batch_size  # stratified: one draw per equal-mass segment
            mass = (np.arange(batch_size) + self.rng.random(batch_size)) * segment
            index = np.minimum(self.tree.find(np.minimum(mass, np.nextafter(total, 0))), self.size - 1)
            if self.spec.importance_weights:
                probability = self.tree.get(index) / total
                weights = (self.size * probability) ** (-self.beta(learner_step))
                weights = (weights / weights.max()).astype(np.float32)
            else:
                weights = np.ones(batch_size, dtype=np.float32)
        return index, {name: array[index] for name, array in self.data.items()}, weights

    def update_td(self, index: np.ndarray, td_error: np.ndarray) -> None:
        """`td` mode: new priorities (|delta| + eps)^alpha for the sampled items; others: no-op."""
        if self.spec.priority != "td" or self.tree is None:
            return
        priority = (np.abs(td_error) + self.spec.td_epsilon) ** self.spec.alpha
        self.tree.update(index, priority)
        self.max_priority = max(self.max_priority, float(priority.max()))

    # -- checkpoints ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {f"data/{name}": array[: self.size] for name, array in self.data.items()}
        if self.tree is not None:
            state["priorities"] = self.tree.get(np.arange(self.size))
        state["meta"] = json.dumps(
            {
                "size": self.size,
                "cursor": self.cursor,
                "inserted": self.inserted,
                "max_priority": self.max_priority,
                "priority": self.spec.priority,
                "rng": self.rng.bit_generator.state,
            }
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        meta = json.loads(state["meta"])
        self.size, self.cursor, self.inserted = meta["size"], meta["cursor"], meta["inserted"]
        self.max_priority = meta["max_priority"]
        self.rng.bit_generator.state = meta["rng"]
        self.data = {}
        for key, array in state.items():
            if key.startswith("data/"):
                array = np.asarray(array)
                storage = np.zeros((max(len(array), min(self._initial, self.capacity)), *array.shape[1:]), array.dtype)
                storage[: len(array)] = array
                self.data[key[len("data/") :]] = storage
        if self.tree is not None and self.size:
            every = np.arange(self.size)
            if "priorities" in state and meta["priority"] == self.spec.priority:
                self.tree.update(every, np.asarray(state["priorities"]))
            elif self.spec.priority == "fsm":  # the mode changed on resume: eq. 6 from the stored l
                distance = self.data["distance_to_goal"][: self.size]
                self.tree.update(every, np.array([self.spec.fsm.priority(float(d)) for d in distance]))
            else:  # changed to td: every item starts at the max priority
                self.tree.update(every, np.full(self.size, self.max_priority))
