"""Training records: one JSON object per line in RUN_DIR/metrics.jsonl, and TensorBoard events.

Every record has `kind` ("train", "episode", "eval", "actor_restart", "checkpoint", "end"),
`learner_step`, `env_steps` and `time` (seconds of training, summed over resumed sessions). On
resume, the records written after the restored checkpoint are dropped from metrics.jsonl (and
purged from TensorBoard), so the curves describe one consistent run.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

SCALARS = {
    "train": ("critic_loss", "actor_loss", "q_mean", "env_steps_per_s", "learner_steps_per_s"),
    "episode": ("episode_return", "length"),
    "eval": ("mean_return", "success_rate"),
}


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """The records of a run; a torn last line (a killed writer) is ignored."""
    path = Path(run_dir) / "metrics.jsonl"
    records = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return records


class MetricsLog:
    def __init__(self, run_dir: Path, resume_step: int | None = None, tensorboard: bool = True):
        self.path = Path(run_dir) / "metrics.jsonl"
        if resume_step is not None:
            kept = [r for r in read_metrics(run_dir) if r.get("learner_step", 0) <= resume_step]
            temporary = self.path.with_name(self.path.name + ".tmp")
            temporary.write_text("".join(json.dumps(record) + "\n" for record in kept))
            os.replace(temporary, self.path)
        self._file = open(self.path, "a", buffering=1)  # noqa: SIM115 - open for the run; close() closes it
        self._writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(Path(run_dir) / "tensorboard"), purge_step=resume_step, flush_secs=10)

    def write(self, kind: str, learner_step: int, env_steps: int, time: float, **values: Any) -> None:
        record = {"kind": kind, "learner_step": learner_step, "env_steps": env_steps, "time": round(time, 3), **values}
        self._file.write(json.dumps(record) + "\n")
        if self._writer is not None:
            for name in SCALARS.get(kind, ()):
                value = values.get(name)
                if isinstance(value, (int, float)):
                    self._writer.add_scalar(f"{kind}/{name}", value, learner_step)  # x: learner steps (paper)

    def close(self) -> None:
        self._file.close()
        if self._writer is not None:
            self._writer.close()
