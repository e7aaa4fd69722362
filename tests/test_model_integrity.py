"""Corrupted or foreign model files are refused with one line; intact ones load unchanged."""

from __future__ import annotations

import numpy as np
import pytest

import cyberplayer
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.learn.model_io import load_policy, save_model


@pytest.fixture(scope="module")
def model_bytes() -> bytes:
    return cyberplayer.pretrained_policy_path().read_bytes()


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    return all(np.array_equal(x, y) for x, y in zip(a.weights, b.weights, strict=True)) and all(
        np.array_equal(x, y) for x, y in zip(a.biases, b.biases, strict=True)
    )


def test_every_flipped_byte_is_refused_or_harmless(tmp_path, model_bytes) -> None:
    good = load_policy(cyberplayer.pretrained_policy_path())
    rng = np.random.default_rng(0)
    refused = 0
    for i, pos in enumerate(rng.choice(len(model_bytes), 60, replace=False)):
        data = bytearray(model_bytes)
        data[pos] ^= 0xFF
        f = tmp_path / f"m{i}.pt"
        f.write_bytes(bytes(data))
        try:
            p = load_policy(f)
        except CyberplayerError as exc:
            assert "\n" not in str(exc)
            refused += 1
            continue
        # Loaded: only if the byte was outside the content (zip padding, say).
        assert _same(p, good) and p.metadata == good.metadata, f"byte {pos} changed the model"
    assert refused >= 40


def test_many_flipped_weight_bytes_are_caught_by_the_content_hash(tmp_path) -> None:
    # Flip bytes inside a weight tensor and repair the zip CRC: only the hash can tell.
    import zipfile

    src = cyberplayer.pretrained_policy_path()
    out = tmp_path / "m.pt"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith("data/0"):
                data = bytes(b ^ 0x01 if k < 64 else b for k, b in enumerate(data))
            zout.writestr(item, data)
    with pytest.raises(CyberplayerError, match="content hash mismatch"):
        load_policy(out)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "not a readable model file"),
        (b"t,x\n0,0.1\n0.03,0.2\n", "not a readable model file"),
        (bytes(range(256)) * 40, "not a readable model file"),
    ],
)
def test_foreign_files_are_refused(tmp_path, content, message) -> None:
    f = tmp_path / "model.pt"
    f.write_bytes(content)
    with pytest.raises(CyberplayerError, match=message):
        load_policy(f)


def test_truncated_files_are_refused(tmp_path, model_bytes) -> None:
    for n in (10, len(model_bytes) // 2, len(model_bytes) - 5):
        f = tmp_path / f"t{n}.pt"
        f.write_bytes(model_bytes[:n])
        with pytest.raises(CyberplayerError):
            load_policy(f)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"signature_lead": -3}, "signature_lead must be a whole number >= 0"),
        ({"signature_lead": 1e9}, "signature_lead must be a whole number >= 0"),
        ({"max_neighbours": 5}, "do not fit N = 5"),
    ],
)
def test_inconsistent_metadata_is_refused(tmp_path, change, message) -> None:
    good = load_policy(cyberplayer.pretrained_policy_path())
    f = tmp_path / "m.pt"
    save_model(f, good, {**good.metadata, **change})  # a valid hash over bad metadata
    with pytest.raises(CyberplayerError, match=message):
        load_policy(f)


def test_a_saved_model_round_trips_with_its_hash(tmp_path) -> None:
    good = load_policy(cyberplayer.pretrained_policy_path())
    f = tmp_path / "m.pt"
    save_model(f, good, dict(good.metadata))
    assert _same(load_policy(f), good)


def test_a_tampered_model_without_its_hash_is_refused(tmp_path, cli) -> None:  # type: ignore[no-untyped-def]
    # Weights multiplied by 100 and the hash entry deleted: integrity is not optional.
    import torch

    payload = torch.load(cyberplayer.pretrained_policy_path(), weights_only=True)
    payload["state_dict"] = {k: v * 100 for k, v in payload["state_dict"].items()}
    del payload["sha256"]
    f = tmp_path / "tampered.pt"
    torch.save(payload, f)
    with pytest.raises(CyberplayerError, match="no content hash"):
        load_policy(f)
    r = cli("export", str(f), "--out", str(tmp_path / "m.onnx"))
    assert r.returncode == 2 and "--trust-unhashed" in r.stderr, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tampered.pt"]
    # Vouched for explicitly, it loads: the weights as written.
    good = load_policy(cyberplayer.pretrained_policy_path())
    p = load_policy(f, trust_unhashed=True)
    assert np.allclose(p.weights[0], 100 * good.weights[0])
