"""`selection:`: a run keeps the policies of its best evaluations and ships the one that wins on fresh seeds."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from locoman.rl import checkpoint
from locoman.rl.metrics import read_metrics
from locoman.rl.policy import load_policy
from locoman.rl.selection import SELECT_SEED_OFFSET, score
from locoman.rl.train import train
from locoman.spec.training import SelectionSpec, TrainingSpec

SPEC = TrainingSpec(
    min_replay=50,
    batch_size=16,
    samples_per_insert=16,
    eval_period=25,
    eval_episodes=1,
    checkpoint_period=100,
    log_period=50,
    network={"policy_layers": [16], "critic_layers": [16]},
    selection={"candidates": 3, "episodes": 2},
)


def test_only_the_policies_of_the_highest_evaluation_returns_are_kept(tmp_path):
    kept = [
        checkpoint.save_candidate(tmp_path, step, {"weights": torch.full((2,), float(step))}, {"eval_return": value}, 3)
        for step, value in ((10, 1.0), (20, 5.0), (30, 3.0), (40, 0.5), (50, 4.0), (60, 3.0))
    ]
    assert kept == [True, True, True, False, True, False]  # 60 ties 30, which was there first
    held = sorted((value, sidecar.stem) for value, sidecar in checkpoint.candidates(tmp_path))
    assert held == [(3.0, "step-000000030"), (4.0, "step-000000050"), (5.0, "step-000000020")]
    files = sorted(path.name for path in (tmp_path / "checkpoints" / "candidates").iterdir())
    assert files == [f"step-0000000{step}.{suffix}" for step in (20, 30, 50) for suffix in ("json", "pt")]
    payload, info = checkpoint.load_candidate(tmp_path / "checkpoints" / "candidates" / "step-000000050.json")
    assert torch.equal(payload["weights"], torch.full((2,), 50.0)) and info["learner_step"] == 50


def test_candidates_rank_on_success_then_return():
    assert score({"success_rate": 0.9, "mean_return": 1.0}) > score({"success_rate": 0.8, "mean_return": 9.0})
    assert score({"success_rate": 0.9, "mean_return": 2.0}) > score({"success_rate": 0.9, "mean_return": 1.0})
    assert score({"success_rate": None, "mean_return": -100.0}) > score({"success_rate": None, "mean_return": -200.0})


def test_best_pt_is_the_candidate_that_scores_highest_on_the_selection_seeds(tmp_path):
    run = tmp_path / "run"
    train("gym:Pendulum-v1", run, 180, SPEC, actors=0)
    sidecars = [sidecar for _, sidecar in checkpoint.candidates(run)]
    assert len(sidecars) == 3
    results = {json.loads(s.read_text())["learner_step"]: json.loads(s.read_text())["selection"] for s in sidecars}
    for result in results.values():  # every candidate on the same fresh seeds
        assert result["episodes"] == 2 and result["seed"] == SPEC.seed + SELECT_SEED_OFFSET
        assert len(result["returns"]) == 2
    winner = max(results, key=lambda step: score(results[step]))
    best = json.loads((run / "checkpoints" / "best.json").read_text())
    assert best["learner_step"] == winner
    assert best["selection"]["mean_return"] == results[winner]["mean_return"]
    shipped, _ = checkpoint.load_policy_payload(run)
    chosen, _ = checkpoint.load_candidate(run / "checkpoints" / "candidates" / f"step-{winner:09d}.json")
    assert all(torch.equal(shipped["policy"][key], chosen["policy"][key]) for key in chosen["policy"])
    rows = [row for row in read_metrics(run) if row["kind"] == "selection"]
    assert [row["learner_step"] for row in rows] == [winner]

    # A resume of the finished run selects again from the results in the sidecars: nothing re-evaluated.
    said: list[str] = []
    train("gym:Pendulum-v1", run, 180, SPEC, actors=0, resume=True, warn=said.append)
    assert not any("evaluating" in line for line in said), said
    assert json.loads((run / "checkpoints" / "best.json").read_text())["learner_step"] == winner


def test_an_ensemble_best_pt_acts_with_the_mean_action_of_the_highest_candidates(tmp_path):
    run = tmp_path / "run"
    spec = SPEC.model_copy(update={"selection": SelectionSpec(candidates=3, episodes=2, ensemble=2)})
    said: list[str] = []
    train("gym:Pendulum-v1", run, 180, spec, actors=0, warn=said.append)
    sidecars = {json.loads(s.read_text())["learner_step"]: s for _, s in checkpoint.candidates(run)}
    results = {step: json.loads(s.read_text())["selection"] for step, s in sidecars.items()}
    top = sorted(results, key=lambda step: score(results[step]), reverse=True)[:2]
    best = json.loads((run / "checkpoints" / "best.json").read_text())
    assert best["ensemble"] == top and best["learner_step"] == top[0]
    assert best["members"][str(top[0])]["mean_return"] == results[top[0]]["mean_return"]
    assert best["selection"]["episodes"] == 2 and best["selection"]["seed"] == SPEC.seed + SELECT_SEED_OFFSET
    assert any("ensemble of learner steps" in line for line in said), said

    shipped = load_policy(run)
    members = [load_policy(sidecars[step].with_suffix(".pt")) for step in top]
    assert shipped.members == 2
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.uniform(-1.0, 1.0, 3).astype(np.float32)
        mean = (members[0].normalized(obs) + members[1].normalized(obs)) / 2
        assert np.allclose(shipped.normalized(obs), mean, atol=1e-6)
        assert np.allclose(shipped(obs), members[0].scaler(mean), atol=1e-5)
    assert not np.allclose(members[0].normalized(obs), members[1].normalized(obs))  # two different actors

    # resumed, the finished run rebuilds the same ensemble from the sidecars: nothing re-evaluated
    said.clear()
    train("gym:Pendulum-v1", run, 180, spec, actors=0, resume=True, warn=said.append)
    assert not any("evaluating" in line for line in said), said
    assert json.loads((run / "checkpoints" / "best.json").read_text())["selection"] == best["selection"]


def test_an_ensemble_is_made_of_the_re_evaluated_candidates():
    with pytest.raises(ValidationError, match=r"selection\.ensemble 4 is more than selection\.candidates 3"):
        SelectionSpec(candidates=3, episodes=2, ensemble=4)


def test_a_resumed_finished_run_neither_evaluates_its_final_policy_again_nor_loses_a_candidate(tmp_path):
    run = tmp_path / "run"
    spec = SPEC.model_copy(update={"selection": SelectionSpec(candidates=50, episodes=1)})  # every evaluation kept
    train("gym:Pendulum-v1", run, 180, spec, actors=0)
    kept = sorted(sidecar.name for _, sidecar in checkpoint.candidates(run))
    evaluations = [row for row in read_metrics(run) if row["kind"] == "eval"]
    said: list[str] = []
    train("gym:Pendulum-v1", run, 180, spec, actors=0, resume=True, warn=said.append)
    assert not any("evaluating" in line for line in said), said
    assert sorted(sidecar.name for _, sidecar in checkpoint.candidates(run)) == kept
    assert [row for row in read_metrics(run) if row["kind"] == "eval"] == evaluations
