"""`locoman plot`: learning curves from the eval records of run directories."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from locoman.cli import main
from locoman.cli.plot_commands import group_curve, parse_baseline, parse_run_groups


def write_run(run_dir, evaluations, success=True):
    """A run directory whose metrics.jsonl holds train noise and these (learner_step, mean_return) evals."""
    run_dir.mkdir(parents=True)
    lines = [{"kind": "train", "learner_step": 1, "env_steps": 10, "time": 1.0, "critic_loss": 0.5}]
    for step, mean_return in evaluations:
        lines.append(
            {
                "kind": "eval",
                "learner_step": step,
                "env_steps": 10 * step,
                "time": float(step),
                "mean_return": mean_return,
                "success_rate": min(1.0, mean_return / 20) if success else None,
                "returns": [mean_return - 1, mean_return + 1],
            }
        )
    lines.append({"kind": "end", "learner_step": evaluations[-1][0], "env_steps": 0, "time": 0.0})
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines) + '{"kind": "ev')
    return run_dir


def plot(*args):
    return CliRunner().invoke(main, ["plot", *map(str, args)])


@pytest.fixture
def two_runs(tmp_path):
    a = write_run(tmp_path / "a", [(0, 2.0), (100, 6.0), (200, 10.0)])
    b = write_run(tmp_path / "b", [(0, 4.0), (50, 6.0), (150, 12.0), (250, 14.0)])
    return a, b


def test_plot_writes_a_png_of_the_requested_size(tmp_path, two_runs):
    out = tmp_path / "curve.png"
    result = plot(*two_runs, "-o", out, "--size", "5x4", "--dpi", "80", "--baseline", "default FSM=11.9,52%")
    assert result.exit_code == 0, result.output
    with Image.open(out) as image:
        image.verify()
    with Image.open(out) as image:
        assert image.format == "PNG" and image.size == (400, 320)
        pixels = np.asarray(image.convert("RGB"))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 10  # curves and bands were drawn, not a blank page


def test_groups_are_aligned_on_the_union_of_steps_within_the_common_range(two_runs):
    curve = group_curve("method 1", list(two_runs))
    assert curve.runs == 2
    assert curve.steps.tolist() == [0, 50, 100, 150, 200]  # run a ends at 200: no extrapolation to 250
    # a: 2, 4, 6, 8, 10 (interpolated); b: 4, 6, 9, 12, 13
    assert curve.return_mean == pytest.approx([3.0, 5.0, 7.5, 10.0, 11.5])
    assert curve.return_std == pytest.approx([1.0, 1.0, 1.5, 2.0, 1.5])
    assert curve.success_mean[-1] == pytest.approx((0.5 + 0.65) / 2)


def test_a_task_without_success_has_no_success_curve(tmp_path):
    run = write_run(tmp_path / "pendulum", [(0, -900.0), (100, -150.0)], success=False)
    assert group_curve("pendulum", [run]).success_mean is None
    out = tmp_path / "pendulum.svg"
    assert plot(run, "-o", out).exit_code == 0 and "<svg" in out.read_text()


def test_labels_group_runs_for_comparison(tmp_path, two_runs):
    a, b = two_runs
    c = write_run(tmp_path / "c", [(0, 1.0), (200, 3.0)])
    groups = parse_run_groups([f"fsm={a}", str(c), f"fsm={b}", f"uniform={c}"])
    assert groups == {"c": [c], "fsm": [a, b], "uniform": [c]}
    out = tmp_path / "compare.png"
    result = plot(f"fsm={a}", f"fsm={b}", f"uniform={c}", "-o", out)
    assert result.exit_code == 0, result.output
    assert "2 curve(s) from 3 run(s)" in result.output


def test_baseline_syntax():
    baseline = parse_baseline("default FSM=11.9,52%")
    assert (baseline.label, baseline.mean_return, baseline.success_rate) == ("default FSM", 11.9, 0.52)
    assert parse_baseline("zero=-1.5").success_rate is None
    result = plot("whatever", "-o", "x.png", "--baseline", "11.9")
    assert result.exit_code == 2 and "LABEL=RETURN" in result.output


def test_a_run_without_evaluations_is_a_one_line_error(tmp_path):
    run = tmp_path / "fresh"
    run.mkdir()
    (run / "metrics.jsonl").write_text(
        json.dumps({"kind": "train", "learner_step": 1, "env_steps": 1, "time": 0}) + "\n"
    )
    result = plot(run, "-o", tmp_path / "curve.png")
    assert result.exit_code == 2
    assert result.output.strip() == f"error: {run}: no evaluation records (kind 'eval') in metrics.jsonl"
    assert not (tmp_path / "curve.png").exists()
    result = plot(tmp_path / "missing", "-o", tmp_path / "curve.png")
    assert result.exit_code == 2 and result.output.count("\n") == 1 and "no such run directory" in result.output


def test_an_unwritable_output_is_a_one_line_error(tmp_path, two_runs):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("")
    for out in (a_file / "curve.png", tmp_path / "no" / "such" / "curve.png"):  # unwritable even as root
        result = plot(*two_runs, "-o", out)
        assert result.exit_code == 1, result.output
        assert result.output.count("\n") == 1 and result.output.startswith(f"error: cannot write {out}")
    assert plot(*two_runs, "-o", tmp_path / "curve.jpeg").exit_code == 2
