"""`locoman run --jobs`: episodes in parallel processes report exactly what one process reports."""

from __future__ import annotations

import json

from click.testing import CliRunner

from locoman.cli import main
from locoman.paths import PROJECT_ROOT

REACH = PROJECT_ROOT / "tasks" / "examples" / "reach.yaml"


def test_jobs_2_reports_the_same_episodes_as_jobs_1_in_seed_order(tmp_path):
    # a reward that depends on where each seed starts the robot, so a mixed-up seed would show
    task = tmp_path / "reach.yaml"
    task.write_text(
        REACH.read_text().replace(
            "  reach: {type: reach, duration: 1.5,",
            "  reach: {type: reach, duration: 1.5, reward: {com_margin: {scale: 0.001}},",
        )
    )
    reports = []
    for jobs in ("1", "2"):
        result = CliRunner().invoke(
            main, ["run", str(task), "--episodes", "2", "--seed", "3", "--jobs", jobs, "--json"]
        )
        assert result.exit_code == 0, result.output
        report = json.loads(result.output)
        for episode in report["episodes_detail"]:
            assert episode.pop("wall_time_s") > 0  # the one figure that depends on the machine
        reports.append(report)
    assert reports[1] == reports[0]
    episodes = reports[0]["episodes_detail"]
    assert [e["seed"] for e in episodes] == [3, 4] and all(e["success"] for e in episodes)
    assert episodes[0]["return"] != episodes[1]["return"]
