"""examples/method_figures.py: its plotting functions on tiny data, and the lab's CSV files."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "examples" / "method_figures.py"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def mf():
    spec = importlib.util.spec_from_file_location("method_figures", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG and path.stat().st_size > 1000


def test_every_figure_is_written_from_tiny_data(mf, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    diffs = ",".join(
        f"{m}{e}" for m in ("phase", "rms", "lag", "k", "sync") for e in ("", "_lo", "_hi")
    )
    (data / "verdicts.csv").write_text(
        f"player,method,mode,seeds,blocks,gate,{diffs}\n"
        "a,q-learning,closed_loop,1,2,0.0,0.3,0.2,0.4,-0.6,-0.7,-0.5,0,,,0.6,0.5,0.7,0.2,0.1,0.3\n"
        "b,imitation,shadow,1,2,0.5,0,-0.1,0.1,0,-0.1,0.1,0,-0.1,0.1,0,-0.1,0.1,0,-0.1,0.1\n"
    )
    (data / "group_size.csv").write_text(
        f"cp,slots,players,neighbours,mode,seeds,blocks,gate,{diffs}\n"
        "n6,6,7,built-in,closed_loop,1,2,0.5,0,-0.1,0.1,0,-0.1,0.1,0,-0.1,0.1,0,-0.1,0.1,0,-0.1,0.1\n"
    )
    (data / "tradeoff.csv").write_text(
        "kind,label,seeds,blocks,rms,sync\nlaw,x,1,1,0.1,0.1\noracle,y,1,1,1.5,0.0\ncp,z,1,1,0.1,0.1\n"
    )
    (data / "gate.csv").write_text(
        "player,mode,equivalent,seeds,blocks,gate\nlaw,closed_loop,yes,1,2,0.5\ncp,shadow,no,1,2,0\n"
    )
    (data / "people.csv").write_text(
        "recording,mover,velocity_sd,development,shadow_gate,shadow_equivalent,shadow_bound,"
        "shadow_metric,closed_loop_gain,closed_loop_gate,closed_loop_equivalent,"
        "closed_loop_bound,closed_loop_metric\n"
        "r@0,fast,1.1,yes,0,no,30,rms,1.02,0.05,no,0.23,rms\n"
        "r@1,slow,0.3,no,0.2,no,0.5,lag,0.99,0.7,yes,0.12,rms\n"
    )
    (data / "sync_by_size.csv").write_text(
        "players,vt_sync,vt_sync_sd,surrogate,surrogate_sd,excess,excess_sd\n"
        "4,0.8,0.05,0.55,0.04,0.25,0.05\n7,0.65,0.06,0.44,0.03,0.21,0.05\n"
    )
    out = tmp_path / "figures"
    oracle = [{"rms": 1.4, "sync": 0.01}, {"rms": 0.0, "sync": 0.09}]
    gate = [{"player": "law", "seeds": 9, "blocks": 2, "gate": 0.5}]
    written = mf.replot(data, out, oracle, gate)
    names = {p.name for p in written}
    assert names == {
        "verdicts.png",
        "group_size.png",
        "oracle.png",
        "gate.png",
        "people.png",
        "sync_by_size.png",
    }
    assert all(_is_png(p) for p in written)

    t = np.arange(50) * 0.03
    x = np.sin(np.outer(np.arange(1, 5), t)) * 0.3
    ov = mf.Overview(
        t=t,
        names=("VT5", "VT6", "VT7", "VT4"),
        target=3,
        closed_loop=x,
        own=x[::-1].copy(),
        neighbours=(0, 2),
    )
    assert _is_png(mf.plot_overview(ov, out / "overview.png"))


def test_an_empty_cell_is_a_missing_number_not_zero(mf):
    assert np.isnan(mf.value({"lag_lo": ""}, "lag_lo"))
    assert np.isnan(mf.value({}, "lag_lo"))
    assert mf.value({"lag": "-0.58"}, "lag") == -0.58


def test_the_lab_csv_files_hold_the_lab_notes_numbers(mf):
    data = REPO / "docs" / "lab" / "data"
    people = mf.read_rows(data / "people.csv")
    assert len(people) == 18
    closed = [r for r in people if r["closed_loop_equivalent"] == "yes"]
    assert len(closed) == 13 and sum(r["mover"] == "fast" for r in closed) == 5
    assert not [r for r in people if r["shadow_equivalent"] == "yes"]
    # The equivalence verdict is the largest CI bound inside the 0.2 margin.
    for r in people:
        for mode in ("shadow", "closed_loop"):
            assert (float(r[f"{mode}_bound"]) < 0.2) == (r[f"{mode}_equivalent"] == "yes")
    # Both criteria (gate >= 60 % too) hold for 4 people in closed loop.
    both = [r for r in closed if float(r["closed_loop_gate"]) >= 0.6]
    assert sorted(r["recording"] for r in both) == [
        "reference2.mat@0",
        "reference2.mat@2",
        "reference2.mat@6",
        "reference2.mat@7",
    ]
    for name in ("verdicts", "group_size"):
        for r in mf.read_rows(data / f"{name}.csv"):
            for short in mf.SHORT:
                lo, mid, hi = (mf.value(r, f"{short}{e}") for e in ("_lo", "", "_hi"))
                if np.isfinite(lo):
                    assert lo <= mid <= hi, (name, r, short)
