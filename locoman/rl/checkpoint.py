"""Atomic, verified checkpoints in RUN_DIR/checkpoints/.

A checkpoint `step-000001234` is up to three files: `.pt` (networks, optimiser, counters), `.replay.pt`
(the replay table, optional) and `.json` (sha256 of the others, counters, eval figure). Each file is
written to a temporary name, fsync'ed and renamed; the `.json` comes last, so a checkpoint without
it, or whose checksums do not match, is incomplete or corrupt and is skipped in favour of the one
before. Loading uses `torch.load(weights_only=True)`: a checkpoint cannot execute code.

`best.pt`/`best.json` hold the policy that scored the highest evaluation return, or, with
`selection.candidates` set, the candidate chosen by re-evaluation at the end of the run. The
candidates are `candidates/step-000001234.pt` + `.json`: the policies of the highest evaluation
returns, with their evaluation (and, once re-evaluated, their `selection` result) in the sidecar.

Every failure to read a checkpoint is a `CheckpointError` whose message is one line naming the file
(never torch's multi-line text, never its advice to load with `weights_only=False`).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import sys
from pathlib import Path
from typing import Any

import torch

FORMAT = 1


class CheckpointError(ValueError):
    """No usable checkpoint; the message is one line for the CLI."""


# What a damaged file or a refused (code-carrying) pickle raises while being read.
_UNREADABLE = (OSError, ValueError, KeyError, RuntimeError, EOFError, pickle.UnpicklingError, CheckpointError)
DAMAGED = ".damaged"  # the suffix of a checkpoint's files that a resume found damaged and set aside


def _reason(error: BaseException) -> str:
    """What is wrong with a file that could not be read, in a few words."""
    if isinstance(error, CheckpointError):
        return str(error)
    if isinstance(error, OSError):
        return error.strerror or type(error).__name__
    if isinstance(error, pickle.UnpicklingError):
        code = re.search(r"GLOBAL (\S+)", str(error))
        if code:  # weights_only refused a pickle that would call code
            return f"it holds Python objects other than tensors ({code.group(1)}), which locoman never loads"
        return "not a PyTorch checkpoint (or a damaged one)"
    if isinstance(error, (RuntimeError, EOFError, KeyError)):
        return "truncated or damaged (not a complete PyTorch file)"
    if isinstance(error, UnicodeDecodeError):
        return "not text"
    if isinstance(error, json.JSONDecodeError):
        return f"not valid JSON ({error.msg}, line {error.lineno})"
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


#: The first bytes of torch.save's zip format, the only one locoman writes.
_ZIP_MAGIC = b"PK\x03\x04"


def _torch_load(path: Path) -> Any:
    try:
        with open(path, "rb") as file:
            head = file.read(len(_ZIP_MAGIC))
    except OSError as error:
        raise CheckpointError(f"{path}: {_reason(error)}") from None
    if not head:
        raise CheckpointError(f"{path}: truncated or damaged (an empty file)")
    if head != _ZIP_MAGIC:  # unpickling arbitrary bytes fails in any way at all (IndexError, ...)
        raise CheckpointError(f"{path}: not a PyTorch checkpoint (or a damaged one)")
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except _UNREADABLE as error:
        raise CheckpointError(f"{path}: {_reason(error)}") from None
    except Exception:  # noqa: BLE001 - a damaged archive's pickle can fail in any way
        raise CheckpointError(f"{path}: truncated or damaged (not a complete PyTorch file)") from None


def _read_sidecar(path: Path, step: bool) -> dict:
    """A `.json` sidecar, checked for the shape `save`/`save_best` write."""
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CheckpointError(f"{path}: {_reason(error)}") from None
    sums = info.get("sha256") if isinstance(info, dict) else None
    if (
        not isinstance(sums, dict)
        or not isinstance(sums.get("pt"), str)
        or not isinstance(sums.get("replay", ""), str)
        or (step and (not isinstance(info.get("learner_step"), int) or isinstance(info["learner_step"], bool)))
    ):
        raise CheckpointError(
            f"{path}: not a checkpoint sidecar (a JSON object with sha256.pt{' and learner_step' if step else ''})"
        )
    return info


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
    # Only checkpoints older than this one go (a resume sets newer, damaged ones aside first), so the
    # newest `keep` complete ones are this one and its predecessors.
    older = [path for path in complete_checkpoints(run_dir) if path.stem < stem]
    for old in older[keep - 1 :]:
        for suffix in (".json", ".pt", ".replay.pt"):  # the sidecar first: a half-deleted one is skipped
            old.with_name(old.stem + suffix).unlink(missing_ok=True)
    return folder / f"{stem}.pt"


def set_aside(sidecar: Path) -> None:
    """Rename a damaged checkpoint's files to `*.damaged`: no longer loaded nor counted, never deleted."""
    stem = sidecar.with_suffix("")
    for suffix in (".json", ".pt", ".replay.pt"):
        path = stem.with_name(stem.name + suffix)
        if path.exists():
            os.replace(path, path.with_name(path.name + DAMAGED))
    _fsync_dir(sidecar.parent)


def save_best(run_dir: Path, payload: dict, info: dict) -> None:
    folder = Path(run_dir) / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    digest = _save_torch(folder / "best.pt", {"format": FORMAT, **payload})
    _write_json(folder / "best.json", {"format": FORMAT, "sha256": {"pt": digest}, **info})


def save_candidate(run_dir: Path, learner_step: int, payload: dict, info: dict, keep: int) -> bool:
    """Keep the policy of an evaluation among the `keep` of the highest `eval_return`; False if it is not one."""
    folder = Path(run_dir) / "checkpoints" / "candidates"
    held = candidates(run_dir)
    ranked = sorted([*held, (info["eval_return"], None)], key=lambda item: item[0], reverse=True)
    if all(path is not None for _, path in ranked[:keep]):
        return False
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"step-{learner_step:09d}"
    digest = _save_torch(folder / f"{stem}.pt", {"format": FORMAT, **payload})
    _write_json(
        folder / f"{stem}.json", {"format": FORMAT, "learner_step": learner_step, "sha256": {"pt": digest}, **info}
    )
    for _, path in ranked[keep:]:
        if path is not None and path.stem != stem:
            path.unlink(missing_ok=True)  # the sidecar first: a half-deleted candidate is not listed
            path.with_suffix(".pt").unlink(missing_ok=True)
    return True


def candidates(run_dir: Path) -> list[tuple[float, Path]]:
    """(evaluation return, sidecar) of each kept candidate policy whose sidecar is readable."""
    folder = Path(run_dir) / "checkpoints" / "candidates"
    found = []
    for sidecar in sorted(folder.glob("step-*.json")) if folder.is_dir() else []:
        try:
            value = _read_sidecar(sidecar, step=True).get("eval_return")
        except CheckpointError:
            continue
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            found.append((float(value), sidecar))
    return found


def load_candidate(sidecar: Path) -> tuple[dict, dict]:
    """(payload, info) of a candidate whose checksum matches; a CheckpointError otherwise."""
    payload, _, info = _verified(sidecar, with_replay=False)
    return payload, info


def save_ensemble(run_dir: Path, payload: dict, steps: list[int]) -> Path:
    """checkpoints/ensemble.pt (+ .json) of the candidates of learner steps `steps`, for its evaluation."""
    folder = Path(run_dir) / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    digest = _save_torch(folder / "ensemble.pt", {"format": FORMAT, **payload})
    _write_json(
        folder / "ensemble.json",
        {"format": FORMAT, "learner_step": steps[0], "sha256": {"pt": digest}, "ensemble": steps},
    )
    return folder / "ensemble.pt"


def ensemble_selection(run_dir: Path, steps: list[int]) -> dict | None:
    """The selection result checkpoints/ensemble.json holds for the ensemble of `steps`, if any."""
    sidecar = Path(run_dir) / "checkpoints" / "ensemble.json"
    if not sidecar.is_file():
        return None
    try:
        info = _read_sidecar(sidecar, step=True)
    except CheckpointError:
        return None
    result = info.get("selection")
    return result if info.get("ensemble") == steps and isinstance(result, dict) else None


def note_selection(sidecar: Path, result: dict) -> None:
    """Add a candidate's re-evaluation to its sidecar (so a resumed selection does not repeat it)."""
    info = _read_sidecar(sidecar, step=True)
    _write_json(sidecar, {**info, "selection": result})


def complete_checkpoints(run_dir: Path) -> list[Path]:
    """`step-*.json` sidecars, newest first (not yet verified)."""
    folder = Path(run_dir) / "checkpoints"
    return sorted(folder.glob("step-*.json"), reverse=True) if folder.is_dir() else []


def _checked(path: Path, digest: str) -> Path:
    try:
        actual = _sha256(path)
    except OSError as error:
        raise CheckpointError(f"{path}: {_reason(error)}") from None
    if actual != digest:
        raise CheckpointError(f"{path}: checksum mismatch (a torn or damaged file)")
    return path


def _verified(sidecar: Path, with_replay: bool) -> tuple[dict, dict | None, dict]:
    info = _read_sidecar(sidecar, step=True)
    stem = sidecar.with_suffix("")
    payload = _torch_load(_checked(stem.with_name(stem.name + ".pt"), info["sha256"]["pt"]))
    if not isinstance(payload, dict):
        raise CheckpointError(f"{stem}.pt: not a locoman checkpoint (no dict of tensors)")
    replay = None
    if with_replay and "replay" in info["sha256"]:
        replay = _torch_load(_checked(stem.with_name(stem.name + ".replay.pt"), info["sha256"]["replay"]))
    return payload, replay, info


def load_step(path: Path, with_replay: bool = True) -> tuple[dict, dict | None, dict]:
    """(payload, replay, info) of one step checkpoint `RUN/checkpoints/step-*.pt`, checked against its sidecar."""
    sidecar = Path(path).with_suffix(".json")
    if not sidecar.is_file():
        raise CheckpointError(f"{path}: not a step checkpoint (no {sidecar.name} beside it)")
    return _verified(sidecar, with_replay)


def load_latest(
    run_dir: Path, with_replay: bool = True, warn=None, skipped: list[Path] | None = None
) -> tuple[dict, dict | None, dict]:
    """The newest checkpoint whose files are complete and match their checksums.

    The sidecars of the newer ones that were skipped (damaged) are appended to `skipped`.
    """
    warn = warn or (lambda message: print(message, file=sys.stderr))
    for sidecar in complete_checkpoints(run_dir):
        try:
            return _verified(sidecar, with_replay)
        except _UNREADABLE as error:
            warn(f"warning: skipping checkpoint {sidecar.stem}: {_reason(error)}")
            if skipped is not None:
                skipped.append(sidecar)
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
        return _torch_load(path), {}
    if not path.is_dir():
        raise CheckpointError(f"{path}: no such run directory or checkpoint file")
    best = path / "checkpoints" / "best.json"
    if which == "best" and best.is_file():
        try:
            return _verify_best(best)
        except _UNREADABLE as error:
            (warn or (lambda m: print(m, file=sys.stderr)))(
                f"warning: best checkpoint unusable ({_reason(error)}); using the latest"
            )
    payload, _, info = load_latest(path, with_replay=False, warn=warn)
    return payload, info


def _verify_best(sidecar: Path) -> tuple[dict, dict]:
    info = _read_sidecar(sidecar, step=False)
    return _torch_load(_checked(sidecar.with_suffix(".pt"), info["sha256"]["pt"])), info


def best_return(run_dir: Path) -> float | None:
    """The evaluation return of `best.pt` when its sidecar says one and its checksum matches, else None."""
    sidecar = Path(run_dir) / "checkpoints" / "best.json"
    try:
        info = _read_sidecar(sidecar, step=False)
        _checked(sidecar.with_suffix(".pt"), info["sha256"]["pt"])
    except CheckpointError:
        return None
    value = info.get("eval_return")
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
