"""The mid-way initialisation cache: recorded stage start states, on disk, keyed by task content.

States come from one default run (the file's parameters, zero action); the key is a hash of the
validated task, the robot's model file and the locoman version, so editing either re-records.
The cache folder is $LOCOMAN_CACHE (default ~/.cache/locoman)/midway.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from locoman import __version__


def cache_dir() -> Path:
    root = Path(os.environ.get("LOCOMAN_CACHE", Path.home() / ".cache" / "locoman"))
    return root / "midway"


def task_key(task: Any) -> str:
    from locoman.robot.description import load_robot_description

    model = load_robot_description(task.robot.name).model_path.read_bytes()
    digest = hashlib.sha256()
    digest.update(task.model_dump_json().encode())
    digest.update(model)
    digest.update(__version__.encode())
    return digest.hexdigest()[:24]


def load_or_record(task: Any, runner: Any) -> dict[str, dict[str, Any]]:
    path = cache_dir() / f"{task.task}-{task_key(task)}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                return {name: {"state": data[f"state_{i}"], **entry} for i, (name, entry) in enumerate(meta.items())}
        except (OSError, ValueError, KeyError):
            pass  # a corrupt cache file is recorded again
    records = runner.record_midway_states()
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {name: {k: v for k, v in r.items() if k != "state"} for name, r in records.items()}
    arrays = {f"state_{i}": r["state"] for i, r in enumerate(records.values())}
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as handle:
        np.savez(handle, meta=json.dumps(meta), **arrays)
    os.replace(handle.name, path)  # atomic: a killed run leaves no half-written cache
    return records
