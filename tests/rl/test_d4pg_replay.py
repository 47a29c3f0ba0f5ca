"""Replay: the sum tree samples in proportion to priority; fsm priorities follow eq. 6; td is PER."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locoman.rl.replay import Replay, SumTree, Transition
from locoman.spec.training import ReplaySpec


def _transition(value: float, distance: float = 0.0) -> Transition:
    obs = {"obs": np.array([value], dtype=np.float32)}
    return Transition(obs, np.array([value], np.float32), value, 0.99, obs, distance)


def test_sum_tree_samples_in_proportion_to_priority():
    tree = SumTree(6)
    priorities = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 10.0])
    tree.update(np.arange(6), priorities)
    assert tree.total == pytest.approx(20.0)
    rng = np.random.default_rng(1234)
    draws = tree.find(rng.random(200_000) * tree.total)
    frequency = np.bincount(draws, minlength=6) / len(draws)
    expected = priorities / priorities.sum()
    assert frequency[4] == 0.0  # priority 0 is never drawn
    # 200 000 draws: the standard error of each frequency is below 0.0012; allow ~4 of them.
    assert np.allclose(frequency, expected, atol=0.005)
    chi2 = float(((frequency - expected) ** 2 / np.where(expected > 0, expected, 1)).sum() * len(draws))
    assert chi2 < 20.5  # 99.96th percentile of chi-square with 4 degrees of freedom


def test_sum_tree_updates_replace_priorities_and_keep_exact_sums():
    tree = SumTree(5)
    tree.update(np.array([0, 1, 2]), np.array([1.0, 1.0, 1.0]))
    tree.update(np.array([1, 1]), np.array([5.0, 5.0]))
    tree.update(np.array([2]), np.array([0.5]))
    assert tree.total == pytest.approx(6.5)
    assert list(tree.get(np.array([0, 1, 2]))) == [1.0, 5.0, 0.5]
    assert set(tree.find(np.array([0.0, 0.99, 1.0, 5.99, 6.0, 6.49]))) == {0, 1, 2}


@pytest.mark.parametrize("rate", [-1.0, 1.0])
def test_fsm_priorities_follow_equation_6(rate):
    spec = ReplaySpec(priority="fsm", fsm={"rate": rate})
    replay = Replay(spec, seed=0)
    distances = [0, 1, 2, 3, 5]
    replay.add([_transition(float(i), distance=d) for i, d in enumerate(distances)])
    expected = [1.0] + [0.3 + 2.0 * math.exp(rate * d) for d in distances[1:]]
    assert replay.tree.get(np.arange(5)) == pytest.approx(expected)
    # ... and they set the sampling frequencies.
    counts = np.zeros(5)
    for step in range(400):
        index, _, _ = replay.sample(64, step)
        counts += np.bincount(index, minlength=5)
    assert counts / counts.sum() == pytest.approx(np.array(expected) / sum(expected), abs=0.01)


def test_fsm_formula_is_configurable():
    spec = ReplaySpec(priority="fsm", fsm={"p_final": 4.0, "base": 0.1, "scale": 1.0, "rate": -2.0})
    assert spec.fsm.priority(0) == 4.0
    assert spec.fsm.priority(1) == pytest.approx(0.1 + math.exp(-2.0))


def test_td_replay_inserts_at_max_priority_and_weights_by_importance():
    spec = ReplaySpec(priority="td", alpha=0.5, beta0=0.4, beta_steps=100)
    replay = Replay(spec, seed=0)
    replay.add([_transition(float(i)) for i in range(4)])
    assert list(replay.tree.get(np.arange(4))) == [1.0] * 4  # new items at the max priority
    replay.update_td(np.array([0, 1, 2, 3]), np.array([3.0, 0.0, 1.0, 8.0]))
    priority = (np.array([3.0, 0.0, 1.0, 8.0]) + spec.td_epsilon) ** 0.5
    assert replay.tree.get(np.arange(4)) == pytest.approx(priority)
    replay.add([_transition(9.0)])
    assert replay.tree.get(np.array([4]))[0] == pytest.approx(priority.max())  # the max seen so far
    index, fields, weights = replay.sample(256, learner_step=0)
    assert weights.max() == pytest.approx(1.0)
    # The rarest item gets the largest weight: (N P(i))^-beta is decreasing in P(i).
    by_item = {int(i): float(w) for i, w in zip(index, weights)}
    assert by_item[min(by_item, key=lambda i: replay.tree.get(np.array([i]))[0])] == pytest.approx(1.0)
    assert np.allclose(fields["reward"], np.array([0.0, 1.0, 2.0, 3.0, 9.0])[index])  # fields match indices
    assert replay.beta(0) == pytest.approx(0.4) and replay.beta(50) == pytest.approx(0.7) and replay.beta(1000) == 1.0


def test_uniform_replay_is_a_ring_buffer_that_grows_lazily():
    replay = Replay(ReplaySpec(size=5), seed=0, initial=2)
    replay.add([_transition(float(i)) for i in range(8)])
    assert len(replay) == 5
    assert sorted(replay.data["reward"].tolist()) == [3.0, 4.0, 5.0, 6.0, 7.0]  # the oldest dropped
    _, fields, weights = replay.sample(1000)
    assert set(fields["reward"].tolist()) == {3.0, 4.0, 5.0, 6.0, 7.0} and np.all(weights == 1)


def test_replay_state_round_trip_samples_the_same_batches():
    spec = ReplaySpec(priority="td")
    replay = Replay(spec, seed=7)
    replay.add([_transition(float(i)) for i in range(50)])
    replay.update_td(np.arange(50), np.linspace(0, 5, 50))
    restored = Replay(spec, seed=0)
    restored.load_state_dict(replay.state_dict())
    first, second = replay.sample(32, 3), restored.sample(32, 3)
    assert np.array_equal(first[0], second[0]) and np.allclose(first[2], second[2])
    restored.add([_transition(99.0)])  # writing goes on where it stopped
    assert len(restored) == 51 and restored.inserted == 51


def test_changing_the_priority_mode_on_resume_recomputes_fsm_priorities():
    uniform = Replay(ReplaySpec(), seed=0)
    uniform.add([_transition(float(i), distance=i) for i in range(3)])
    fsm = Replay(ReplaySpec(priority="fsm"), seed=0)
    fsm.load_state_dict(uniform.state_dict())
    assert fsm.tree.get(np.arange(3)) == pytest.approx([1.0, 0.3 + 2 * math.exp(-1), 0.3 + 2 * math.exp(-2)])
