"""The group of a game as one value: :class:`Group`.

A group is its members (paper VT numbers, the target last), their role, the interaction
topology with its parameters, and the motor signatures given to some members from files.
The command line, training, validation, assessment and the environments used to pass the
group around as text (``"validation"``, ``"5,6,7,4"``, ``"1*500,4*500"``) and parse it
where they needed it; :meth:`Group.parse` is now the one parser of that text and of the
signature options, and the parsed, checked, frozen object is what they pass on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from cyberplayer.core.errors import CyberplayerError, is_decimal
from cyberplayer.game import graphs
from cyberplayer.game.presets import (
    GROUPS,
    ROLES,
    VirtualTrainerSpec,
    group_members,
    neighbour_positions,
    paper_vt,
    parse_members,
    parse_vt,
    signature_positions,
)

__all__ = ["Group", "MemberSignature", "MemberVT"]

#: Rows of booleans: an adjacency matrix that keeps a frozen dataclass hashable.
BoolRows = tuple[tuple[bool, ...], ...]


@dataclass(frozen=True)
class MemberSignature:
    """A motor signature read from a file for some members of a group.

    Attributes
    ----------
    key : str
        Who gets it: ``"VTk"`` every copy of VT k, ``"#i"`` the i-th member alone
        (1-based), ``""`` every member.
    file : str
        Any file :func:`cyberplayer.game.signature.load` reads.
    index : int or None
        The recording of a struct-array ``.mat`` (0-based).
    neighbours_only : bool
        The target (the last member) is never given it: ``"VTk"`` then means every copy
        of VT k among the target's possible neighbours (training's ``group_signatures``).
    """

    key: str
    file: str
    index: int | None = None
    neighbours_only: bool = False


@dataclass(frozen=True)
class MemberVT:
    """A fitted VT (``fit-vt``'s ``vt.json``) in some seats of a group: its parameters and
    its signature replace the member's (:func:`cyberplayer.game.fitted_vt.load_vt`).

    Attributes
    ----------
    key : str
        Who plays it: ``"VTk"`` every copy of VT k, ``"#i"`` the i-th member alone
        (1-based).
    file : str
        The ``vt.json`` (or its folder), its signature file beside it.
    """

    key: str
    file: str


@dataclass(frozen=True)
class Group:
    """The players of a game, their interaction topology and their motor signatures.

    Build it with :meth:`parse` from a preset name or a members list (the text the
    command line, ``DQNConfig.group`` and ``ValidationConfig.group`` hold), with
    :meth:`from_options` from command-line or TOML option names, with :meth:`from_dict`
    from :meth:`to_dict`, or directly. Every constructor checks everything on the spot:
    one :class:`~cyberplayer.core.errors.CyberplayerError` line naming the problem.

    Attributes
    ----------
    members : tuple of int
        Paper VT numbers (1..7), the target last; at least two.
    preset : str or None
        The name of :data:`cyberplayer.game.presets.GROUPS` the members came from.
    role : str
        Every member's role (:data:`cyberplayer.game.presets.ROLES`).
    topology : str
        Interaction graph (:data:`cyberplayer.game.graphs.TOPOLOGIES`).
    adjacency : tuple of tuple of bool, optional
        The graph of ``topology="custom"``, one row per member.
    adjacency_file : str, optional
        The file ``adjacency`` was read from (provenance only).
    centre, p
        A star's centre, the edge probability of ``"erdos-renyi"``.
    signatures : tuple of MemberSignature
        Signatures from files, applied in order (a later one wins for a member).
    matlab_dir : str, optional
        A folder of the authors' Markov-chain models: every member's default signature.
    vts : tuple of MemberVT
        Fitted VTs in some seats (after the signatures: a fitted VT brings its own).

    Examples
    --------
    >>> g = Group.parse("5,6*2,4", topology="star", centre=3)
    >>> g.members, g.target, g.target_vt, g.neighbours
    ((5, 6, 6, 4), 3, 4, (5, 6, 6))
    >>> [vt.name for vt in g.vt_specs()]
    ['VT5', 'VT6', 'VT6', 'VT4']
    >>> g.graph_options()
    {'topology': 'star', 'adjacency': None, 'centre': 3}
    >>> Group.from_dict(g.to_dict()) == g
    True
    >>> Group.parse("validation").label, Group.parse("1,1,4").label
    ('validation', '1*2,4')
    >>> Group.parse("5,9,4")
    Traceback (most recent call last):
    ...
    cyberplayer.core.errors.CyberplayerError: unknown virtual trainer '9' (the paper has VT1..VT7)
    """

    members: tuple[int, ...]
    preset: str | None = None
    role: str = "joint_improviser"
    topology: str = "random"
    adjacency: BoolRows | None = None
    adjacency_file: str | None = None
    centre: int | None = None
    p: float | None = None
    signatures: tuple[MemberSignature, ...] = field(default=())
    matlab_dir: str | None = None
    vts: tuple[MemberVT, ...] = field(default=())

    def __post_init__(self) -> None:
        if isinstance(self.members, str):
            raise CyberplayerError(
                f"Group members must be VT numbers; parse text with Group.parse({self.members!r})"
            )
        members = tuple(parse_vt(str(k)) for k in self.members)
        if len(members) < 2:
            raise CyberplayerError(f"a group needs at least two players, got {len(members)}")
        object.__setattr__(self, "members", members)
        if self.preset is not None and GROUPS.get(self.preset) != members:
            raise CyberplayerError(
                f"preset {self.preset!r} is not the group {','.join(map(str, members))}"
            )
        if self.role not in ROLES:
            raise CyberplayerError(f"unknown role {self.role!r}; choose one of {', '.join(ROLES)}")
        if self.adjacency is not None:
            rows = tuple(tuple(bool(b) for b in row) for row in np.asarray(self.adjacency))
            object.__setattr__(self, "adjacency", rows)
        topology = self.topology_object()  # the topology's own checks
        if topology.adjacency is not None and len(topology.adjacency) != len(members):
            where = f" {self.adjacency_file!r}" if self.adjacency_file else ""
            raise CyberplayerError(
                f"adjacency matrix{where} has {len(topology.adjacency)} nodes but the group "
                f"has {len(members)} players"
            )
        sigs = tuple(
            s if isinstance(s, MemberSignature) else MemberSignature(**s) for s in self.signatures
        )
        object.__setattr__(self, "signatures", sigs)
        for s in sigs:
            self.positions(s, context=f"signature {s.key!r}")
        vts = tuple(v if isinstance(v, MemberVT) else MemberVT(**v) for v in self.vts)
        object.__setattr__(self, "vts", vts)
        from cyberplayer.game.fitted_vt import read_vt

        for v in vts:
            signature_positions(v.key, members, context=f"--vt {v.key}={v.file}")
            read_vt(v.file)  # every parameter and the signature file checked now

    # ------------------------------------------------------------------ constructors
    @classmethod
    def parse(
        cls,
        members_or_preset: str,
        *,
        role: str = "joint_improviser",
        topology: str = "random",
        adjacency: str | Path | ArrayLike | None = None,
        centre: int | None = None,
        p: float | None = None,
        signatures: Sequence[str] = (),
        neighbour_signatures: str = "",
        target_signature: str = "",
        matlab_dir: str | Path | None = None,
        vts: Sequence[str] = (),
        target_vt: str = "",
    ) -> Group:
        """The group named by a preset (``"validation"``) or a members list
        (``"5,6,7,4"``, ``"VT1*500,4*500"``: ``VTk*N`` is N copies, the target last).

        Parameters
        ----------
        members_or_preset : str
            A name of :data:`cyberplayer.game.presets.GROUPS` or a members list.
        role, topology, centre, p
            As the attributes.
        adjacency : path or array_like, optional
            The matrix of ``topology="custom"``, or a file
            :func:`cyberplayer.game.graphs.load_adjacency` reads.
        signatures : sequence of str
            The command line's ``--signature`` options, ``[KEY=]FILE[@INDEX]``: KEY
            ``VTk`` every copy of VT k, ``#i`` the i-th member alone, none every member;
            ``@INDEX`` the recording of a struct-array ``.mat``.
        neighbour_signatures : str
            Training's ``group_signatures``, ``"VTk=FILE;#i=FILE"``: as ``signatures``
            but never for the target (an error names it), each file checked to exist.
        target_signature : str
            A signature file for the target, applied last.
        matlab_dir : path, optional
            A folder of the authors' models, checked to exist.
        vts : sequence of str
            The command line's ``--vt`` options, ``KEY=FILE``: the fitted VT of FILE (a
            ``vt.json`` or its folder) for every copy of VT k (KEY ``VTk``) or for the
            i-th member alone (``#i``).
        target_vt : str
            A fitted VT for the target (the last member), applied last.
        """
        text = members_or_preset
        if not isinstance(text, str):
            raise CyberplayerError(f"group must be a group preset or a members list, got {text!r}")
        preset = text if text in GROUPS else None
        looks_like_members = (
            "," in text or "*" in text or is_decimal(text.strip().upper().removeprefix("VT"))
        )
        ks = group_members(text) if preset or not looks_like_members else parse_members(text)
        if matlab_dir is not None and not Path(matlab_dir).is_dir():
            raise CyberplayerError(f"signature folder {str(matlab_dir)!r} not found")
        if topology not in graphs.TOPOLOGIES:
            raise CyberplayerError(
                f"unknown topology {topology!r}; choose one of {', '.join(graphs.TOPOLOGIES)}"
            )
        adjacency_file = None
        if topology == "custom":
            if adjacency is None:
                raise CyberplayerError(
                    "topology 'custom' needs an adjacency matrix (--adjacency FILE)"
                )
            if isinstance(adjacency, str | Path):
                adjacency_file = str(adjacency)
                adjacency = graphs.load_adjacency(adjacency)
        elif adjacency is not None:
            raise CyberplayerError(
                f"an adjacency matrix is only used with topology 'custom', not {topology!r}"
            )
        sigs = [
            *_signature_options(signatures, ks),
            *_neighbour_signatures(neighbour_signatures, ks),
        ]
        if target_signature:
            sigs.append(MemberSignature(key=f"#{len(ks)}", file=str(target_signature)))
        return cls(
            members=ks,
            preset=preset,
            role=role,
            topology=topology,
            adjacency=None if adjacency is None else _rows(adjacency),
            adjacency_file=adjacency_file,
            centre=centre,
            p=p,
            signatures=tuple(sigs),
            matlab_dir=None if matlab_dir is None else str(matlab_dir),
            vts=(
                *_vt_options(vts, ks),
                *((MemberVT(key=f"#{len(ks)}", file=str(target_vt)),) if target_vt else ()),
            ),
        )

    @classmethod
    def from_options(cls, options: Mapping[str, Any]) -> Group:
        """The group of the command line's (or a TOML table's) group options: ``members``
        (or ``group``) overriding ``preset``, ``role``, ``topology``, ``adjacency`` (a
        file), ``centre``, ``p``, ``signature`` (a list of ``--signature`` values) and
        ``matlab_signatures`` (a folder); absent or None keys take the defaults.

        >>> Group.from_options({"members": "1*2,4", "preset": "all"}).members
        (1, 1, 4)
        """
        known = (
            *("members", "group", "preset", "role", "topology", "adjacency", "centre", "p"),
            *("signature", "matlab_signatures", "vt"),
        )
        o = {k: v for k, v in options.items() if k in known and v is not None}
        text = o.get("members") or o.get("group") or o.get("preset", "validation")
        return cls.parse(
            text,
            role=o.get("role", "joint_improviser"),
            topology=o.get("topology", "random"),
            adjacency=o.get("adjacency"),
            centre=o.get("centre"),
            p=o.get("p"),
            signatures=list(o.get("signature", ())),
            matlab_dir=o.get("matlab_signatures"),
            vts=list(o.get("vt", ())),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary; :meth:`from_dict` reads it back to an equal group."""
        return {
            "members": list(self.members),
            "preset": self.preset,
            "role": self.role,
            "topology": self.topology,
            "adjacency": None if self.adjacency is None else [list(r) for r in self.adjacency],
            "adjacency_file": self.adjacency_file,
            "centre": self.centre,
            "p": self.p,
            "signatures": [
                {
                    "key": s.key,
                    "file": s.file,
                    "index": s.index,
                    "neighbours_only": s.neighbours_only,
                }
                for s in self.signatures
            ],
            "matlab_dir": self.matlab_dir,
            # only when set: the dictionaries (and hashes) of groups without stay as they were
            **({"vts": [{"key": v.key, "file": v.file} for v in self.vts]} if self.vts else {}),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Group:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise CyberplayerError(f"unknown group keys: {', '.join(sorted(unknown))}")
        if "members" not in d:
            raise CyberplayerError("a group needs its members")
        kw = dict(d)
        kw["members"] = tuple(kw["members"])
        if kw.get("adjacency") is not None:
            kw["adjacency"] = _rows(kw["adjacency"])
        kw["signatures"] = tuple(MemberSignature(**s) for s in kw.get("signatures", ()))
        kw["vts"] = tuple(MemberVT(**v) for v in kw.get("vts", ()))
        return cls(**kw)

    # ------------------------------------------------------------------ what callers use
    def __len__(self) -> int:
        return len(self.members)

    @property
    def target(self) -> int:
        """Index of the target (the last member)."""
        return len(self.members) - 1

    @property
    def target_vt(self) -> int:
        """The target's VT number."""
        return self.members[-1]

    @property
    def neighbours(self) -> tuple[int, ...]:
        """The VT numbers of the target's possible neighbours (every member but the last)."""
        return self.members[:-1]

    @property
    def names(self) -> tuple[str, ...]:
        """``("VT5", "VT6", "VT7", "VT4")``."""
        return tuple(f"VT{k}" for k in self.members)

    @property
    def label(self) -> str:
        """The preset's name, or the members list with runs as ``k*N`` (``"1*500,4*500"``)."""
        if self.preset is not None:
            return self.preset
        runs: list[list[int]] = []
        for k in self.members:
            if runs and runs[-1][0] == k:
                runs[-1][1] += 1
            else:
                runs.append([k, 1])
        return ",".join(f"{k}*{c}" if c > 1 else str(k) for k, c in runs)

    def positions(self, signature: MemberSignature, *, context: str = "signature") -> list[int]:
        """The member positions ``signature`` applies to (a one-line error for a VT not in
        the group, a position outside it, or the target of a neighbours-only signature)."""
        if not signature.key:
            if signature.neighbours_only:
                return list(range(self.target))
            return list(range(len(self.members)))
        if not signature.neighbours_only:
            return signature_positions(signature.key, self.members, context=context)
        out = neighbour_positions(signature.key, self.members, context=context)
        if not out:
            raise CyberplayerError(
                f"{context}: {signature.key.strip()} is not a neighbour (the target "
                f"is the last member: use target_signature)"
            )
        return out

    def vt_specs(self) -> list[VirtualTrainerSpec]:
        """The members as virtual trainers, target last, each signature file loaded and
        applied in order (a later one wins), then each fitted VT in its seats."""
        from cyberplayer.game import signature as sig
        from cyberplayer.game.fitted_vt import load_vt

        overrides: dict[int, Any] = {}
        for s in self.signatures:
            loaded = sig.load(Path(s.file), index=s.index)
            overrides.update(dict.fromkeys(self.positions(s), loaded))
        specs = [
            paper_vt(k, role=self.role, matlab_dir=self.matlab_dir, signature=overrides.get(i))
            for i, k in enumerate(self.members)
        ]
        for v in self.vts:
            fitted = load_vt(v.file, role=self.role)
            for i in signature_positions(v.key, self.members, context=f"--vt {v.key}"):
                specs[i] = fitted
        return specs

    def neighbour_signature_files(self) -> dict[str, str]:
        """The neighbours-only signatures as {key: file}, in the order given (training's
        ``group_signatures``, recorded in a model's metadata)."""
        out: dict[str, str] = {}
        for s in self.signatures:
            if s.neighbours_only:
                out[s.key] = s.file
        return out

    def topology_object(self) -> graphs.Topology:
        """The :class:`~cyberplayer.game.graphs.Topology` the engine draws graphs from."""
        return graphs.Topology(
            name=self.topology,
            centre=self.centre,
            p=self.p,
            adjacency=None if self.adjacency is None else cast(Any, np.array(self.adjacency)),
        )

    def topology_options(self) -> tuple[dict[str, object], np.ndarray | None]:
        """``(options, adjacency)`` as :func:`cyberplayer.game.simulation.simulate` takes
        them: the star's centre and the edge probability when set, the custom matrix."""
        opts: dict[str, object] = {}
        if self.centre is not None:
            opts["centre"] = self.centre
        if self.p is not None:
            opts["p"] = self.p
        adjacency = None if self.adjacency is None else np.array(self.adjacency, dtype=bool)
        return opts, adjacency

    def graph_options(self) -> dict[str, Any]:
        """The topology as ``ValidationConfig`` / ``AssessConfig`` fields."""
        opts, _ = self.topology_options()
        return {"topology": self.topology, "adjacency": self.adjacency, **opts}

    def describe(self) -> dict[str, Any]:
        """JSON-ready description for metadata: the label, the members' names, the
        target, the topology and who carries which signature file."""
        out: dict[str, Any] = {
            "group": self.label,
            "members": list(self.names),
            "target": self.names[-1],
            "role": self.role,
            **self.graph_options(),
        }
        if out["adjacency"] is not None:
            out["adjacency"] = [[int(b) for b in r] for r in self.adjacency or ()]
        if self.adjacency_file:
            out["adjacency_file"] = self.adjacency_file
        if self.signatures:
            out["signatures"] = {
                f"#{i + 1}": s.file for s in self.signatures for i in self.positions(s)
            }
        if self.matlab_dir:
            out["matlab_dir"] = self.matlab_dir
        if self.vts:
            out["vts"] = {
                f"#{i + 1}": v.file
                for v in self.vts
                for i in signature_positions(v.key, self.members, context="--vt")
            }
        return out


def _rows(matrix: ArrayLike) -> BoolRows:
    return tuple(tuple(bool(b) for b in row) for row in np.asarray(matrix))


def _signature_options(specs: Sequence[str], members: tuple[int, ...]) -> list[MemberSignature]:
    """``[KEY=]FILE[@INDEX]`` options, each checked against the group (one-line error
    opening with ``--signature 'SPEC'``)."""
    if isinstance(specs, str):
        specs = [specs]
    out = []
    for spec in specs:
        key, sep, rest = spec.partition("=")
        if not sep:
            key, rest = "", spec
        path_text, at, index_text = rest.rpartition("@")
        if not at or not is_decimal(index_text):
            path_text, index = rest, None
        else:
            index = int(index_text)
        if key:
            signature_positions(key, members, context=f"--signature {spec!r}")
        out.append(MemberSignature(key=_key(key), file=path_text, index=index))
    return out


def _vt_options(specs: Sequence[str], members: tuple[int, ...]) -> list[MemberVT]:
    """``KEY=FILE`` options of ``--vt`` (KEY ``VTk`` or ``#i``), each checked against the
    group (one-line error opening with ``--vt 'SPEC'``)."""
    if isinstance(specs, str):
        specs = [specs]
    out = []
    for spec in specs:
        key, sep, path = spec.partition("=")
        if not sep or not key.strip() or not path.strip():
            raise CyberplayerError(
                f"--vt {spec!r}: give VTk=FILE or '#i=FILE' (FILE: a fit-vt vt.json or its folder)"
            )
        signature_positions(key, members, context=f"--vt {spec!r}")
        out.append(MemberVT(key=_key(key), file=path.strip()))
    return out


def _neighbour_signatures(text: str, members: tuple[int, ...]) -> list[MemberSignature]:
    """``"VTk=FILE;#i=FILE"`` (training's ``group_signatures``), each entry checked: its
    form, that it names a neighbour, that its file exists."""
    if not isinstance(text, str):
        raise CyberplayerError(
            f"group_signatures must be text such as 'VT5=a.npz;#2=b.npz', got {text!r}"
        )
    out = []
    for entry in filter(None, (e.strip() for e in text.split(";"))):
        key, sep, path = entry.partition("=")
        if not sep or not path.strip():
            raise CyberplayerError(f"group_signatures entry {entry!r}: give VTk=FILE or #i=FILE")
        where = f"group_signatures entry {entry!r}"
        if not neighbour_positions(key, members, context=where):
            raise CyberplayerError(
                f"{where}: {key.strip()} is not a neighbour (the target "
                f"is the last member: use target_signature)"
            )
        if not Path(path.strip()).is_file():
            raise CyberplayerError(f"{where}: file not found")
        out.append(MemberSignature(key=_key(key), file=path.strip(), neighbours_only=True))
    return out


def _key(key: str) -> str:
    """``"vt6"`` -> ``"VT6"``; ``"#3"`` and ``""`` as they are (stripped)."""
    key = key.strip()
    return key if not key or key.startswith("#") else f"VT{parse_vt(key)}"
