"""Atomic, verified checkpoints in RUN_DIR/checkpoints/.

A checkpoint `step-000001234` is up to three files: `.pt` (networks, optimiser, counters), `.replay.pt`
(the replay table, optional) and `.json` (sha256 of the others, counters, eval figure). Each file is
written to a temporary name, fsync'ed and renamed; the `.json` comes last, so a checkpoint without
it, or whose checksums do not match, is incomplete or corrupt and is skipped in favour of the one
before. Loading uses `torch.load(weights_only=True)`: a checkpoint cannot execute code.

`best.pt`/`best.json` hold the policy that scored the highest evaluation return.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import sys
from pathlib import Path
from typing import Any

import torch

FORMAT = 1


class CheckpointError(ValueError):
    """No usable checkpoint; the message is one line for the CLI."""


# What a damaged file or a refused (code-carrying) pickle raises while being read.
_UNREADABLE = (OSError, ValueError, KeyError, RuntimeError, EOFError, pickle.UnpicklingError, CheckpointError)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_atomic(path: Path, write) -> None:
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as handle:
        write(handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)


def _save_torch(path: Path, payload: Any) -> str:
    _write_atomic(path, lambda handle: torch.save(payload, handle))
    return _sha256(path)


def _write_json(path: Path, data: dict) -> None:
    _write_atomic(path, lambda handle: handle.write(json.dumps(data, indent=1).encode()))
    _fsync_dir(path.parent)


def save(run_dir: Path, learner_step: int, payload: dict, replay: dict | None, info: dict, keep: int = 2) -> Path:
    """Write checkpoint `learner_step`; keep the newest `keep` complete ones."""
    folder = Path(run_dir) / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"step-{learner_step:09d}"
    sums = {"pt": _save_torch(folder / f"{stem}.pt", {"format": FORMAT, **payload})}
    if replay is not None:
        sums["replay"] = _save_torch(folder / f"{stem}.replay.pt", replay)
    _write_json(folder / f"{stem}.json", {"format": FORMAT, "learner_step": learner_step, "sha256": sums, **info})
    for old in complete_checkpoints(run_dir)[keep:]:
        for suffix in (".json", ".pt", ".replay.pt"):  # the sidecar first: a half-deleted one is skipped
            old.with_name(old.stem + suffix).unlink(missing_ok=True)
    return folder / f"{stem}.pt"


def save_best(run_dir: Path, payload: dict, info: dict) -> None:
    folder = Path(run_dir) / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    digest = _save_torch(folder / "best.pt", {"format": FORMAT, **payload})
    _write_json(folder / "best.json", {"format": FORMAT, "sha256": {"pt": digest}, **info})


def complete_checkpoints(run_dir: Path) -> list[Path]:
    """`step-*.json` sidecars, newest first (not yet verified)."""
    folder = Path(run_dir) / "checkpoints"
    return sorted(folder.glob("step-*.json"), reverse=True) if folder.is_dir() else []


def _verified(sidecar: Path, with_replay: bool) -> tuple[dict, dict | None, dict]:
    info = json.loads(sidecar.read_text())
    stem = sidecar.with_suffix("")
    main = stem.with_name(stem.name + ".pt")
    if _sha256(main) != info["sha256"]["pt"]:
        raise CheckpointError(f"{main.name}: checksum mismatch")
    payload = torch.load(main, weights_only=True, map_location="cpu")
    replay = None
    if with_replay and "replay" in info["sha256"]:
        replay_path = stem.with_name(stem.name + ".replay.pt")
        if _sha256(replay_path) != info["sha256"]["replay"]:
            raise CheckpointError(f"{replay_path.name}: checksum mismatch")
        replay = torch.load(replay_path, weights_only=True, map_location="cpu")
    return payload, replay, info


def load_latest(run_dir: Path, with_replay: bool = True, warn=None) -> tuple[dict, dict | None, dict]:
    """The newest checkpoint whose files are complete and match their checksums."""
    warn = warn or (lambda message: print(message, file=sys.stderr))
    for sidecar in complete_checkpoints(run_dir):
        try:
            return _verified(sidecar, with_replay)
        except _UNREADABLE as error:
            warn(f"warning: skipping checkpoint {sidecar.stem}: {str(error).splitlines()[0] if str(error) else type(error).__name__}")
    raise CheckpointError(f"{run_dir}: no complete checkpoint in {Path(run_dir) / 'checkpoints'}")


def load_policy_payload(path: Path, which: str = "best", warn=None) -> tuple[dict, dict]:
    """(payload, info) of a run directory's best (or latest) checkpoint, or of one `.pt` file."""
    path = Path(path)
    if path.is_file():
        sidecar = path.with_suffix(".json")
        if sidecar.is_file():
            if path.name == "best.pt":
                return _verify_best(sidecar)
            payload, _, info = _verified(sidecar, with_replay=False)
            return payload, info
        return torch.load(path, weights_only=True, map_location="cpu"), {}
    if not path.is_dir():
        raise CheckpointError(f"{path}: no such run directory or checkpoint file")
    best = path / "checkpoints" / "best.json"
    if which == "best" and best.is_file():
        try:
            return _verify_best(best)
        except _UNREADABLE as error:
            (warn or (lambda m: print(m, file=sys.stderr)))(f"warning: best checkpoint unusable ({error}); using the latest")
    payload, _, info = load_latest(path, with_replay=False, warn=warn)
    return payload, info


def _verify_best(sidecar: Path) -> tuple[dict, dict]:
    info = json.loads(sidecar.read_text())
    main = sidecar.with_suffix(".pt")
    if _sha256(main) != info["sha256"]["pt"]:
        raise CheckpointError(f"{main}: checksum mismatch")
    return torch.load(main, weights_only=True, map_location="cpu"), info
