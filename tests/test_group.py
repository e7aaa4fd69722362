"""The frozen :class:`~cyberplayer.game.group.Group`: the one parser of a group's text and
signature options, its round trip, and the same object from the command line, validation,
assessment, training and the environments."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import presets
from cyberplayer.game.group import Group, MemberSignature
from cyberplayer.game.signature import load as load_signature


def _motion(spec: presets.VirtualTrainerSpec) -> np.ndarray:
    return spec.signature.generate(30, np.random.default_rng(0))[0]


@pytest.mark.parametrize(
    ("text", "members", "preset"),
    [
        ("training", (1, 2, 3, 4), "training"),
        ("validation", (5, 6, 7, 4), "validation"),
        ("all", (1, 2, 3, 5, 6, 7, 4), "all"),
        ("5,6,7,4", (5, 6, 7, 4), None),
        ("VT5, vt6*2 ,4", (5, 6, 6, 4), None),
        ("1*3,4*2", (1, 1, 1, 4, 4), None),
    ],
)
def test_presets_and_members_lists(text, members, preset) -> None:
    g = Group.parse(text)
    assert (g.members, g.preset, len(g), g.target, g.target_vt) == (
        members,
        preset,
        len(members),
        len(members) - 1,
        4,
    )
    assert g.neighbours == members[:-1]
    assert [vt.name for vt in g.vt_specs()] == [f"VT{k}" for k in members]
    assert g.vt_specs() == presets.group(text)


def test_a_large_population_is_labelled_by_runs() -> None:
    g = Group.parse("1*500,4*500")
    assert len(g) == 1000 and g.label == "1*500,4*500"
    assert Group.parse("5,6,6,4").label == "5,6*2,4"
    assert Group.parse("validation").label == "validation"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("nobody", "unknown group preset 'nobody'; choose one of all, training, validation"),
        ("5,9,4", "unknown virtual trainer '9' (the paper has VT1..VT7)"),
        ("5*0,4", "--members item '5*0': the count after '*' must be a positive integer"),
        ("5", "a group needs at least two players, got '5'"),
    ],
)
def test_a_bad_members_text_is_one_line(text, message) -> None:
    with pytest.raises(CyberplayerError) as err:
        Group.parse(text)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_signatures_by_vt_and_by_position_later_wins(tmp_path, person_signature) -> None:
    a = person_signature(tmp_path / "a.npz")
    b = tmp_path / "b.csv"
    t = np.arange(2000) * 0.03
    b.write_text("t,x\n" + "".join(f"{x:.2f},{0.3 * np.sin(1.3 * x):.4f}\n" for x in t))
    # VT6 (both copies) gets a, then member #3 (the second VT6) b: b wins there.
    g = Group.parse("5,6,6,4", signatures=[f"VT6={a}", f"#3={b}"])
    assert g.signatures == (MemberSignature("VT6", str(a)), MemberSignature("#3", str(b)))
    assert g.positions(g.signatures[0]) == [1, 2] and g.positions(g.signatures[1]) == [2]
    specs, plain = g.vt_specs(), presets.group("5,6,6,4")
    np.testing.assert_array_equal(
        _motion(specs[1]), _motion(presets.paper_vt(6, signature=load_signature(a)))
    )
    np.testing.assert_array_equal(
        _motion(specs[2]), _motion(presets.paper_vt(6, signature=load_signature(b)))
    )
    assert specs[0] == plain[0] and specs[3] == plain[3]
    # The other order: a overwrites b on #3.
    h = Group.parse("5,6,6,4", signatures=[f"#3={b}", f"VT6={a}"]).vt_specs()
    np.testing.assert_array_equal(_motion(h[2]), _motion(specs[1]))
    # No key: every member, the target included.
    every = Group.parse("5,4", signatures=[str(a)]).vt_specs()
    np.testing.assert_array_equal(_motion(every[0]), _motion(every[1]))
    assert g.describe()["signatures"] == {"#2": str(a), "#3": str(b)}


def test_neighbour_signatures_and_the_target_signature(tmp_path, person_signature) -> None:
    a = person_signature(tmp_path / "a.npz")
    # "VT4" among the neighbours of a group with two VT4: only the first copy.
    g = Group.parse("4,5,4", neighbour_signatures=f"vt4={a}", target_signature=str(a))
    assert g.signatures == (
        MemberSignature("VT4", str(a), neighbours_only=True),
        MemberSignature("#3", str(a)),
    )
    assert [g.positions(s) for s in g.signatures] == [[0], [2]]
    assert g.neighbour_signature_files() == {"VT4": str(a)}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"signatures": ["#9=SIG"]},
            "--signature '#9=SIG': member '#9' is not in the group of 4",
        ),
        ({"signatures": ["VT1=SIG"]}, "--signature 'VT1=SIG': VT1 is not in the group"),
        (
            {"neighbour_signatures": "VT4=SIG"},
            "group_signatures entry 'VT4=SIG': VT4 is not a neighbour (the target is the last",
        ),
        (
            {"neighbour_signatures": "#4=SIG"},
            "group_signatures entry '#4=SIG': #4 is not a neighbour",
        ),
        ({"neighbour_signatures": "#0=SIG"}, "member '#0' is not in the group of 4"),
        ({"neighbour_signatures": "VT6"}, "group_signatures entry 'VT6': give VTk=FILE or #i=FILE"),
        (
            {"neighbour_signatures": "VT6=missing.npz"},
            "group_signatures entry 'VT6=missing.npz': file not found",
        ),
        ({"role": "dancer"}, "unknown role 'dancer'"),
        ({"topology": "moebius"}, "unknown topology 'moebius'"),
        ({"topology": "custom"}, "topology 'custom' needs an adjacency matrix"),
        ({"adjacency": np.ones((4, 4))}, "an adjacency matrix is only used with topology 'custom'"),
        ({"topology": "star", "p": 0.5}, "p applies only to the 'erdos-renyi' topology"),
        ({"matlab_dir": "nowhere/at/all"}, "signature folder 'nowhere/at/all' not found"),
    ],
)
def test_bad_options_are_one_line(tmp_path, person_signature, kwargs, message) -> None:
    sig = person_signature(tmp_path / "p.npz")
    kwargs = {
        k: [s.replace("SIG", str(sig)) for s in v] if isinstance(v, list) else v
        for k, v in kwargs.items()
    }
    if isinstance(kwargs.get("neighbour_signatures"), str):
        kwargs["neighbour_signatures"] = kwargs["neighbour_signatures"].replace("SIG", str(sig))
    message = message.replace("SIG", str(sig))
    with pytest.raises(CyberplayerError) as err:
        Group.parse("5,6,6,4", **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_missing_signature_file_is_named_when_loaded(tmp_path) -> None:
    g = Group.parse("validation", signatures=[f"VT5={tmp_path / 'gone.npz'}"])
    with pytest.raises(CyberplayerError, match=r"gone\.npz"):
        g.vt_specs()


def test_a_custom_graph_from_a_file(tmp_path) -> None:
    f = tmp_path / "ring.csv"
    f.write_text("0,1,0,1\n1,0,1,0\n0,1,0,1\n1,0,1,0\n")
    g = Group.parse("validation", topology="custom", adjacency=f)
    assert g.adjacency_file == str(f)
    assert g.topology_object().graph(4).astype(int).tolist() == [
        [0, 1, 0, 1],
        [1, 0, 1, 0],
        [0, 1, 0, 1],
        [1, 0, 1, 0],
    ]
    opts, adjacency = g.topology_options()
    assert opts == {} and adjacency is not None and adjacency.dtype == bool
    assert (
        g.graph_options()["adjacency"]
        == ((False, True, False, True), (True, False, True, False)) * 2
    )
    with pytest.raises(
        CyberplayerError, match=r"ring.csv' has 4 nodes but the group has 5 players"
    ):
        Group.parse("5,6,6,7,4", topology="custom", adjacency=f)


def test_round_trip_through_json(tmp_path, person_signature) -> None:
    sig = person_signature(tmp_path / "p.npz")
    for g in (
        Group.parse("validation"),
        Group.parse("1*3,5,4", topology="star", centre=2, role="leader"),
        Group.parse("5,6,4", topology="erdos-renyi", p=0.4, signatures=[f"#1={sig}@0"]),
        Group.parse("5,6,4", topology="custom", adjacency=np.ones((3, 3)) - np.eye(3)),
        Group.parse("5,6,4", neighbour_signatures=f"VT6={sig}", target_signature=str(sig)),
    ):
        again = Group.from_dict(json.loads(json.dumps(g.to_dict())))
        assert again == g and hash(again) == hash(g)
    with pytest.raises(CyberplayerError, match="unknown group keys: colour"):
        Group.from_dict({"members": [5, 4], "colour": "red"})


def test_plain_construction_is_checked() -> None:
    assert Group((5, 6, 7, 4)) == Group.parse("5,6,7,4")
    assert Group((5, 6, 7, 4), preset="validation") == Group.parse("validation")
    with pytest.raises(CyberplayerError, match="preset 'training' is not the group 5,6,7,4"):
        Group((5, 6, 7, 4), preset="training")
    with pytest.raises(CyberplayerError, match=r"parse text with Group\.parse"):
        Group("5,6,7,4")  # type: ignore[arg-type]
    with pytest.raises(CyberplayerError, match="member '#5' is not in the group of 4"):
        Group((5, 6, 7, 4), signatures=(MemberSignature("#5", "x.npz"),))


def _assess_args(**kw: object) -> argparse.Namespace:
    from cyberplayer.app.main import _parse

    argv = ["assess", "--out", "unused"]
    for k, v in kw.items():
        argv += [f"--{k}", str(v)]
    return _parse(argv)


def test_train_validate_and_assess_share_one_group() -> None:
    from cyberplayer.app.cli import group_from_args
    from cyberplayer.evaluation.assessment import AssessConfig
    from cyberplayer.evaluation.validation import ValidationConfig
    from cyberplayer.learn.dqn import DQNConfig

    text = "1*2,5,6,4"
    from_cli = group_from_args(_assess_args(members=text))
    from_training = DQNConfig(group=text).training_group()
    from_validation = ValidationConfig(group=text).to_group()
    from_assessment = AssessConfig(group=text).to_group()
    assert from_cli == from_training == from_validation == from_assessment == Group.parse(text)
    assert from_cli.members == (1, 1, 5, 6, 4)
    # The string stays the configuration's field, stored as given.
    assert DQNConfig(group=text).to_dict()["group"] == text
    star = group_from_args(_assess_args(members=text, topology="star", centre=4))
    assert ValidationConfig(group=text, **star.graph_options()).to_group() == star


def test_the_environments_take_a_group() -> None:
    from cyberplayer.envs.mirror_game import MirrorGameEnv, VectorMirrorGame
    from cyberplayer.envs.pettingzoo import MirrorGameParallelEnv

    g = Group.parse("5,6,6,4", topology="star", centre=0)
    game = VectorMirrorGame(2, group=g)
    assert list(game.members) == g.vt_specs()
    by_text = VectorMirrorGame(2, group="5,6,6,4", topology="star", centre=0)
    a, _ = game.reset(seed=3)
    b, _ = by_text.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    assert len(MirrorGameEnv(group=g)._game.members) == 4
    assert MirrorGameParallelEnv(group=g).possible_agents == [f"player_{i}" for i in range(4)]
    with pytest.raises(CyberplayerError, match="a Group carries its topology: give topology"):
        VectorMirrorGame(1, group=g, topology="ring")
