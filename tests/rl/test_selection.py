"""`selection:`: a run keeps the policies of its best evaluations and ships the one that wins on fresh seeds."""

from __future__ import annotations

import json

import torch

from locoman.rl import checkpoint
from locoman.rl.metrics import read_metrics
from locoman.rl.selection import SELECT_SEED_OFFSET, score
from locoman.rl.train import train
from locoman.spec.training import TrainingSpec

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
