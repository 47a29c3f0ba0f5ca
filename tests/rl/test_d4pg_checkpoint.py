"""Checkpoints: atomic, verified, the previous one used when the newest is corrupt; no code runs on load."""

from __future__ import annotations

import json
import os

import pytest
import torch

from locoman.rl import checkpoint


def _save(run_dir, step: int, value: float) -> None:
    payload = {"weights": torch.full((3,), value)}
    checkpoint.save(run_dir, step, payload, {"data/reward": torch.arange(4.0)}, {"env_steps": step * 2})


def test_latest_checkpoint_round_trip_and_only_the_newest_two_kept(tmp_path):
    for step in (100, 200, 300):
        _save(tmp_path, step, float(step))
    payload, replay, info = checkpoint.load_latest(tmp_path)
    assert torch.equal(payload["weights"], torch.full((3,), 300.0))
    assert torch.equal(replay["data/reward"], torch.arange(4.0))
    assert info["learner_step"] == 300 and info["env_steps"] == 600
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == [
        "step-000000200.json",
        "step-000000200.pt",
        "step-000000200.replay.pt",
        "step-000000300.json",
        "step-000000300.pt",
        "step-000000300.replay.pt",
    ]


@pytest.mark.parametrize("damage", ["flip_a_byte", "truncate", "replay", "no_sidecar"])
def test_a_corrupt_or_partial_newest_checkpoint_falls_back_to_the_previous(tmp_path, damage):
    _save(tmp_path, 100, 1.0)
    _save(tmp_path, 200, 2.0)
    folder = tmp_path / "checkpoints"
    newest = folder / "step-000000200.pt"
    if damage == "flip_a_byte":
        data = bytearray(newest.read_bytes())
        data[len(data) // 2] ^= 0xFF
        newest.write_bytes(bytes(data))
    elif damage == "truncate":  # a kill during the write of a file renamed too early would look like this
        newest.write_bytes(newest.read_bytes()[:100])
    elif damage == "replay":
        (folder / "step-000000200.replay.pt").write_bytes(b"garbage")
    else:  # killed between the .pt rename and the sidecar: the checkpoint is incomplete
        (folder / "step-000000200.json").unlink()
    warnings = []
    payload, _, info = checkpoint.load_latest(tmp_path, warn=warnings.append)
    assert info["learner_step"] == 100 and torch.equal(payload["weights"], torch.full((3,), 1.0))
    assert len(warnings) == (0 if damage == "no_sidecar" else 1)


def test_no_usable_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="no complete checkpoint"):
        checkpoint.load_latest(tmp_path, warn=lambda message: None)


class _Exploit:
    def __reduce__(self):
        return (os.system, (f"touch {_Exploit.marker}",))


def test_loading_never_executes_code(tmp_path):
    _Exploit.marker = tmp_path / "pwned"
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    torch.save({"policy_meta": {}, "x": _Exploit()}, folder / "step-000000001.pt")
    digest = checkpoint._sha256(folder / "step-000000001.pt")  # a valid checksum: only weights_only stops it
    (folder / "step-000000001.json").write_text(json.dumps({"learner_step": 1, "sha256": {"pt": digest}}))
    from locoman.rl.policy import load_policy

    with pytest.raises(checkpoint.CheckpointError):
        load_policy(tmp_path, which="latest")
    assert not _Exploit.marker.exists()
