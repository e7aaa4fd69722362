"""Bad input that scales, hangs or hides in a file's fields: refused before any work, in one
line with exit status 2, nothing written.

The memory estimates are checked against a fixed 4 GiB of available memory (the test
replaces :func:`cyberplayer.core.limits.available_memory`), so they hold on any machine.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io

from cyberplayer.core.errors import CyberplayerError


@pytest.fixture
def four_gib(monkeypatch: pytest.MonkeyPatch) -> None:
    import cyberplayer.core.limits as limits

    monkeypatch.setattr(limits, "available_memory", lambda: 4 << 30)


def _refused(cli: Any, tmp: Path, argv: list[Any], words: str) -> str:  # type: ignore[misc]
    """Run ``argv`` (``{tmp}`` replaced): exit 2, one ``error:`` line holding ``words``, and
    the folder holds what it held before."""
    before = {p: p.read_bytes() if p.is_file() else None for p in tmp.rglob("*")}
    args = [str(a).replace("{tmp}", str(tmp)) for a in argv]
    r = cli(*args)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (args, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert words in lines[0], (words, lines[0])
    after = {p: p.read_bytes() if p.is_file() else None for p in tmp.rglob("*")}
    assert after == before, "files written, changed or removed"
    return lines[0]


def _recording(path: Path, x: np.ndarray, step: float = 0.03, v: float | None = None) -> Path:
    rows = "".join(
        f"{k * step:.6g},{a:.5f}" + ("" if v is None else f",{v:g}") + "\n" for k, a in enumerate(x)
    )
    path.write_text(("t,x\n" if v is None else "t,x,v\n") + rows)
    return path


def _moving(n: int = 2000) -> np.ndarray:
    return 0.3 * np.sin(2 * np.arange(n) * 0.03)


# ------------------------------------------------ memory estimates before allocation


def test_a_replay_buffer_that_cannot_fit_is_refused_with_its_estimate(
    cli, tmp_path, four_gib
) -> None:
    line = _refused(
        cli,
        tmp_path,
        [
            "train",
            "--set",
            "buffer_size=10000000",
            "--set",
            "max_neighbours=64",
            "--out",
            "{tmp}/out",
        ],
        "a replay buffer of 10000000 transitions of 257 inputs (buffer_size) needs about",
    )
    # 10^7 rows of two 257-float32 observations and 16 bytes: 19.3 GiB.
    assert "19.3 GiB" in line and "4 GiB is available" in line


def test_replay_buffer_estimate_is_the_arrays_it_allocates() -> None:
    from cyberplayer.learn.replay import ReplayBuffer

    buf = ReplayBuffer(1000, 13)
    allocated = sum(a.nbytes for a in (buf.obs, buf.next_obs, buf.action, buf.reward))
    assert allocated + buf.bootstrap.nbytes == 1000 * (8 * 13 + 16)


def test_a_markov_fit_with_too_many_states_is_refused_before_fitting(
    cli, tmp_path, four_gib
) -> None:
    _recording(tmp_path / "rec.csv", _moving())
    _refused(
        cli,
        tmp_path,
        ["signature", "fit", "{tmp}/rec.csv", "--states", "100000", "--out", "{tmp}/s.npz"],
        "a Markov signature of 100000 states and 1 codewords needs about",
    )


# ---------------------------------------------- .npy headers of every array of a file


def _fitted(tmp: Path, cli: Any) -> dict[str, np.ndarray]:  # type: ignore[misc]
    _recording(tmp / "rec.csv", _moving())
    assert cli("signature", "fit", tmp / "rec.csv", "--out", tmp / "s.npz").returncode == 0
    with np.load(tmp / "s.npz", allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    (tmp / "rec.csv").unlink()
    (tmp / "s.npz").unlink()
    return out


def _npz_with_entry(path: Path, arrays: dict[str, np.ndarray], name: str, raw: bytes) -> Path:
    """An .npz of ``arrays`` whose entry ``name`` is the bytes ``raw``."""
    with zipfile.ZipFile(path, "w") as zf:
        for k, a in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
            zf.writestr(f"{k}.npy", raw if k == name else buf.getvalue())
    return path


def _header_only(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


@pytest.mark.parametrize(
    ("entry", "raw", "words"),
    [
        ("transition", _header_only((100_000, 100_000)), "its header promises shape"),
        ("codebook", _header_only((60, 4)) + b"\0" * 8, "the entry holds 8 B"),
        ("emission", _header_only((3,), "|O"), "unsupported dtype '|O'"),
        ("transition", b"\x93NUMPY\x09\x00", "unsupported .npy format version (9, 0)"),
        ("transition", b"\x93NUMPY\x01\x00\x40\x00{'descr'", "not a readable .npy header"),
    ],
    ids=["tens-of-GiB", "short", "objects", "bad-version", "cut-header"],
)
def test_every_array_of_a_signature_file_keeps_its_header_promise(
    cli, tmp_path, entry, raw, words
) -> None:
    bad = _npz_with_entry(tmp_path / "bad.npz", _fitted(tmp_path, cli), entry, raw)
    line = _refused(
        cli,
        tmp_path,
        [
            "validate",
            "--signature",
            f"VT4={bad}",
            "--trials",
            "2",
            "--duration",
            "10",
            "--out",
            "{tmp}/out",
        ],
        words,
    )
    assert f"entry {entry!r}" in line


def _checkpoint(tmp: Path) -> Path:
    from cyberplayer.learn.dqn import DQNTrainer, preset

    config = preset("paper", max_trials=2, min_trials=0, trial_s=1.0, buffer_size=64)
    DQNTrainer(config, seed=3).save_checkpoint(tmp / "checkpoint.npz")
    return tmp / "checkpoint.npz"


def _rewrite_checkpoint(path: Path, edit: Any) -> None:  # type: ignore[misc]
    """Apply ``edit(header)`` and store the checkpoint with a matching content hash (the
    hash is for integrity, not a secret: a tampered file can carry a valid one)."""
    from cyberplayer.learn.dqn import _checkpoint_hash

    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    header = json.loads(str(data.pop("header")))
    edit(header)
    header["sha256"] = _checkpoint_hash(data, header)
    np.savez(path, **data, header=np.array(json.dumps(header)))


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda h: h.pop("config"), "checkpoint has no 'config' field"),
        (lambda h: h.pop("seed"), "checkpoint has no 'seed' field"),
        (lambda h: h.update(config=["preset", "paper"]), "'config' must be a dict, got list"),
        (lambda h: h.update(seed="3"), "'seed' must be a int, got str"),
        (lambda h: h.update(seed=True), "'seed' must be a int, got bool"),
        (lambda h: h.update(seed=2**70), "seed 1180591620717411303424 is out of range"),
        (lambda h: h.update(epsilon=[0.5]), "'epsilon' must be a int or float, got list"),
        (lambda h: h["config"].update(preset=["paper"]), "preset must be a name"),
        (lambda h: h["config"].update(mode=["shadow"]), "unknown mode ('shadow',)"),
        (lambda h: h.update(logs=[1]), "'logs' must hold one mapping per trial"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_a_checkpoint_whose_header_fields_are_wrong_is_refused(cli, tmp_path, edit, words) -> None:
    from cyberplayer.learn.dqn import DQNTrainer

    ckpt = _checkpoint(tmp_path)
    _rewrite_checkpoint(ckpt, edit)
    with pytest.raises(CyberplayerError, match=r"checkpoint|preset|mode") as err:
        DQNTrainer.from_checkpoint(ckpt)
    assert words in str(err.value) and "\n" not in str(err.value)
    _refused(cli, tmp_path, ["train", "--resume", "--out", "{tmp}"], words)


def test_a_checkpoint_entry_promising_tens_of_gib_is_refused_before_reading(tmp_path) -> None:
    from cyberplayer.learn.dqn import DQNTrainer

    ckpt = _checkpoint(tmp_path)
    with np.load(ckpt, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    _npz_with_entry(ckpt, data, "replay_obs", _header_only((1 << 20, 1 << 20), "<f4"))
    with pytest.raises(CyberplayerError, match="entry 'replay_obs': its header promises"):
        DQNTrainer.from_checkpoint(ckpt)


def _model_with_scaling(tmp: Path, edit: Any) -> Path:  # type: ignore[misc]
    import torch

    from cyberplayer.learn.model_io import content_hash
    from cyberplayer.policy.pretrained import pretrained_policy_path

    payload = torch.load(pretrained_policy_path(), map_location="cpu", weights_only=True)
    edit(payload["metadata"]["input_scaling"])
    payload["sha256"] = content_hash(payload["state_dict"], payload["metadata"])
    torch.save(payload, tmp / "bad.pt")
    return tmp / "bad.pt"


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (
            lambda s: s.update(scale=2.0),
            "must have the fields gain, xoffset and ymin; unknown: scale",
        ),
        (lambda s: s.pop("gain"), "must have the fields gain, xoffset and ymin; missing: gain"),
        (lambda s: s.update(ymin="low"), "field 'ymin' must be one finite number"),
        (lambda s: s.update(ymin=[1.0, 2.0]), "field 'ymin' must be one finite number"),
        (lambda s: s.update(gain=["a"] * len(s["gain"])), "field 'gain' must be 13 finite"),
        (lambda s: s.update(xoffset=s["xoffset"][:-1]), "field 'xoffset' must be 13 finite"),
        (lambda s: s.update(gain=[math.inf] * len(s["gain"])), "field 'gain' must be 13"),
        (lambda s: s.update(ymin=True), "field 'ymin' must be one finite number"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_a_model_whose_scaling_block_is_wrong_is_refused(cli, tmp_path, edit, words) -> None:
    bad = _model_with_scaling(tmp_path, edit)
    _refused(
        cli,
        tmp_path,
        ["validate", "--model", bad, "--trials", "2", "--duration", "10", "--out", "{tmp}/o"],
        words,
    )


# ------------------------------------------------------------------------ hangs


def test_a_recording_in_milliseconds_is_refused_not_upsampled(cli, tmp_path) -> None:
    _recording(tmp_path / "ms.csv", _moving(), step=30.0)  # 0.03 s written as 30
    words = "one sample every 30 s is too slow for the motion"
    _refused(cli, tmp_path, ["signature", "fit", "{tmp}/ms.csv", "--out", "{tmp}/s.npz"], words)
    sim = ["simulate", "--signature", "VT4={tmp}/ms.csv", "--duration", "5", "--out", "{tmp}/o"]
    _refused(cli, tmp_path, sim, words)


def test_a_recording_that_never_moves_is_refused_by_fit_and_emulate(cli, tmp_path) -> None:
    _recording(tmp_path / "still.csv", np.full(2000, 0.1))
    words = "the recording never moves (its positions span 0 of the track"
    _refused(cli, tmp_path, ["signature", "fit", "{tmp}/still.csv", "--out", "{tmp}/s"], words)
    _refused(cli, tmp_path, ["emulate", "{tmp}/still.csv", "--quick", "--out", "{tmp}/o"], words)


def test_a_lead_calibration_beyond_its_bound_is_refused_before_it_starts(cli, tmp_path) -> None:
    _refused(
        cli,
        tmp_path,
        [
            "train",
            "--preset",
            "dqn_signature",
            "--set",
            "mode=shadow",
            "--set",
            "group=VT1*60,VT4",
            "--set",
            "max_neighbours=60",
            "--out",
            "{tmp}/o",
        ],
        "the lead calibration would play 200 trials of 60 s with 61 players (2.44e+07",
    )


def test_the_default_group_calibration_is_within_the_bound() -> None:
    from cyberplayer.learn.anticipation import MAX_CALIBRATION_WORK

    assert 200 * 2000 * 4 * 4 == MAX_CALIBRATION_WORK  # the 16-player group of the docs


# ------------------------------------------------------- accepted bad / exit statuses


def test_a_signature_compare_shorter_than_one_frame_is_refused(cli, tmp_path) -> None:
    from cyberplayer.core.constants import DT, FRAME_LEN

    _recording(tmp_path / "rec.csv", _moving())
    assert (
        cli("signature", "fit", tmp_path / "rec.csv", "--out", tmp_path / "s.npz").returncode == 0
    )
    base = ["signature", "compare", "{tmp}/s.npz", "{tmp}/rec.csv", "--out", "{tmp}/cmp"]
    for short in ("0.5", "1.79"):
        _refused(cli, tmp_path, [*base, "--duration", short], "shorter than one frame")
    one_frame = [a.replace("{tmp}", str(tmp_path)) for a in base]
    assert cli(*one_frame, "--duration", str(FRAME_LEN * DT)).returncode == 0


def test_complex_numbers_in_a_mat_recording_are_refused(cli, tmp_path) -> None:
    x = _moving(500).astype(complex)
    x[3] += 0.01j
    rec = np.zeros(1, dtype=[("x", "O"), ("v", "O")])
    rec[0]["x"], rec[0]["v"] = x, x
    scipy.io.savemat(tmp_path / "cpx.mat", {"cpx": rec})
    sim = ["simulate", "--signature", "VT4={tmp}/cpx.mat@0", "--duration", "5", "--out", "{tmp}/o"]
    _refused(cli, tmp_path, sim, "cpx.mat: recording 0 holds complex numbers")


def test_complex_numbers_in_a_markov_matrix_are_refused() -> None:
    from cyberplayer.game.signature.markov import MarkovChainSignature

    P = np.eye(3, dtype=complex)
    with pytest.raises(CyberplayerError, match="transition matrix holds complex numbers"):
        MarkovChainSignature(P, np.eye(3), np.zeros((60, 3)))


def test_a_set_value_that_is_a_list_of_lists_is_refused_not_flattened(cli, tmp_path) -> None:
    (tmp_path / "c.toml").write_text("[set]\nhidden = [[8, 8]]\n")
    _refused(
        cli,
        tmp_path,
        ["train", "--config", "{tmp}/c.toml", "--out", "{tmp}/o"],
        "set.hidden: [[8, 8]] is not a number, text or flat list",
    )
    (tmp_path / "s.toml").write_text(
        "[grid]\nseeds = [0]\ntargets = ['builtin']\n[assess]\n[train.set]\nhidden = [[8], [8]]\n"
    )
    _refused(cli, tmp_path, ["sweep", "{tmp}/s.toml", "--out", "{tmp}/o"], "train.set.hidden")


def test_a_signature_velocity_of_1e308_is_an_input_error_not_a_fault(cli, tmp_path) -> None:
    _recording(tmp_path / "v.csv", _moving(), v=1e308)
    words = "recorded velocity reaches 1e+308 track units/s"
    sim = ["simulate", "--signature", "VT4={tmp}/v.csv", "--duration", "5", "--out", "{tmp}/o"]
    _refused(cli, tmp_path, sim, words)
    _refused(cli, tmp_path, ["signature", "fit", "{tmp}/v.csv", "--out", "{tmp}/s"], words)


@pytest.mark.parametrize("command", [["assess", "--blocks", "1"], ["sweep", "{tmp}/s.toml"]])
def test_an_unreachable_ray_address_exits_2(cli, tmp_path, command) -> None:
    (tmp_path / "s.toml").write_text("[grid]\nseeds = [0]\ntargets = ['builtin']\n[assess]\n")
    _refused(
        cli,
        tmp_path,
        [*command, "--address", "ray://127.0.0.1:1", "--out", "{tmp}/o"],
        "cannot reach 127.0.0.1:1",
    )


# ---------------------------------------------------------------- specs that scale


def _spec(tmp: Path, seeds: str, targets: str = "['builtin']", extra: str = "") -> Path:
    (tmp / "s.toml").write_text(
        f"[grid]\nseeds = {seeds}\ntargets = {targets}\n{extra}[assess]\nblocks = 1\n"
    )
    return tmp / "s.toml"


def test_a_sweep_of_half_a_million_seeds_is_refused_in_one_line(cli, tmp_path) -> None:
    _spec(tmp_path, f"[{', '.join(map(str, range(500_000)))}]")
    _refused(
        cli,
        tmp_path,
        ["sweep", "{tmp}/s.toml", "--out", "{tmp}/o"],
        "the grid's cells (seeds x targets x overrides): 500,000 is more than the limit",
    )


def test_sweep_duplicates_are_named_one_each(tmp_path) -> None:
    from cyberplayer.app.sweep.spec import _first_repeat, load_spec

    assert _first_repeat([3, 1, 4, 1, 5, 4]) == (1,) and _first_repeat([1, 2]) is None
    seeds = [*list(range(40000)), 17]
    with pytest.raises(CyberplayerError, match=r"grid.seeds repeats a seed: 17$"):
        load_spec(_spec(tmp_path, str(seeds)))
    # Two (target, override) pairs that make the same cell ids: "a-b" + "c" and "a" + "b-c".
    rec = _recording(tmp_path / "rec.csv", _moving())
    spec = _spec(
        tmp_path,
        str(list(range(20_000))),
        targets=f"[{{file = '{rec}', name = 'a-b'}}, {{file = '{rec}', name = 'a'}}]",
        extra="[grid.overrides.c]\n[grid.overrides.b-c]\n",
    )
    with pytest.raises(CyberplayerError, match="two cells are both named 'a-b-c-s00000'"):
        load_spec(spec)


_PROTOCOL = """
[[rooms]]
name = "a"
participants = ["P1"]
[[rooms]]
name = "b"
participants = ["{second}"]
[[seats]]
kind = "human"
[[seats]]
kind = "vt"
preset = 4
[[blocks]]
repeat = {repeat}
conditions = [{{topology = "complete", duration = 1.2}}, {{topology = "ring", duration = 1.2}}]
"""


def test_a_protocol_of_millions_of_trials_is_refused(cli, tmp_path) -> None:
    from cyberplayer.app.live.protocol import load_protocol

    p = tmp_path / "p.toml"
    p.write_text(_PROTOCOL.format(second="P2", repeat=3_000_000))
    with pytest.raises(CyberplayerError, match="6,000,000 is more than the limit of 10,000"):
        load_protocol(p)
    p.write_text(_PROTOCOL.format(second="P2", repeat=5000))
    assert len(load_protocol(p).plan(1)) == 10_000
    serve = ["serve", "--protocol", "{tmp}/p.toml", "--record", "{tmp}/rec", "--port", "0"]
    p.write_text(_PROTOCOL.format(second="P2", repeat=5001))
    _refused(cli, tmp_path, serve, "10,002 is more than the limit")


def test_a_protocol_repeating_a_participant_in_another_room_starts_no_room(cli, tmp_path) -> None:
    (tmp_path / "p.toml").write_text(_PROTOCOL.format(second="P1", repeat=1))
    _refused(
        cli,
        tmp_path,
        ["serve", "--protocol", "{tmp}/p.toml", "--record", "{tmp}/rec", "--port", "0"],
        "rooms[1]: participant 'P1' is already seated in room 'a'",
    )
