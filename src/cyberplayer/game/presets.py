"""Named presets: the seven virtual trainers of the paper and its two groups.

Paper section 4.1 gives each VT_i its (omega, theta_p, theta_s); theta_v = 0.05 and
eta = 1e-4 for all, alpha = 1, beta = 2, gamma = -1 (docs/original.md). The experiments use
the joint-improviser role for every VT; the leader and follower roles of docs/original.md
override (omega, theta_p, theta_s, theta_v).

Groups (paper section 4.1): training = VT1, VT2, VT3, VT4; validation = VT5, VT6, VT7, VT4.
In both the target VT4 sits last (index 3).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from cyberplayer.core.errors import CyberplayerError, is_decimal
from cyberplayer.game.names import GROUPS as GROUPS
from cyberplayer.game.names import ROLES as ROLES
from cyberplayer.game.optimal_control import FOLLOWER, LEADER, VTParams
from cyberplayer.game.signature import MarkovChainSignature, Signature, builtin_signature

if TYPE_CHECKING:
    from collections.abc import Sequence


#: Paper section 4.1: VT_i -> (omega rad/s, theta_p, theta_s).
PAPER_VT: dict[int, tuple[float, float, float]] = {
    1: (0.75, 0.8, 0.15),
    2: (0.4, 0.8, 0.15),
    3: (0.5, 0.8, 0.15),
    4: (0.75, 0.8, 0.15),
    5: (1.0, 0.75, 0.2),
    6: (0.8, 0.85, 0.1),
    7: (0.5, 0.75, 0.2),
}

#: The VT the cyber player learns to emulate (paper section 4.1).
TARGET_VT = 4


@dataclass(frozen=True)
class VirtualTrainerSpec:
    """One virtual trainer: its control parameters and its motor signature.

    Attributes
    ----------
    name : str
        Label used in files and plots (``"VT4"``).
    params : VTParams
        HKB and optimal-control parameters.
    signature : Signature
        Source of the reference velocity ``v_sigma`` (paper Eq. 4).
    role : str
        ``"joint_improviser"`` (the paper's experiments), ``"leader"`` or ``"follower"``.
    """

    name: str
    params: VTParams
    signature: Signature
    role: str = "joint_improviser"

    def describe(self) -> dict[str, object]:
        """JSON-ready description for ``meta.json``."""
        return {
            "name": self.name,
            "role": self.role,
            "params": self.params.as_dict(),
            "signature": getattr(self.signature, "name", type(self.signature).__name__),
        }


def role_params(params: VTParams, role: str) -> VTParams:
    """Return ``params`` with the role's overrides of docs/original.md applied."""
    if role == "joint_improviser":
        return params
    if role == "leader":
        return replace(params, **LEADER)
    if role == "follower":
        return replace(params, **FOLLOWER)
    raise CyberplayerError(f"unknown role {role!r}; choose one of {', '.join(ROLES)}")


def matlab_signature(k: int, directory: str | Path) -> MarkovChainSignature:
    """The authors' Markov-chain signature of VT ``k`` from a directory of their files.

    ``directory`` must hold ``trained_MM_player{k}.mat`` and ``codebook256.mat``.
    """
    d = Path(directory)
    return MarkovChainSignature.from_matlab(d / f"trained_MM_player{k}.mat", d / "codebook256.mat")


def paper_vt(
    k: int,
    *,
    role: str = "joint_improviser",
    signature: Signature | None = None,
    matlab_dir: str | Path | None = None,
) -> VirtualTrainerSpec:
    """Virtual trainer ``VT{k}`` of the paper (k = 1..7).

    The motor signature is, in order of precedence, ``signature``, the authors' model
    ``k`` read from ``matlab_dir``, or the built-in default signature ``k``.
    """
    if k not in PAPER_VT:
        raise CyberplayerError(f"unknown virtual trainer VT{k}; the paper has VT1..VT7")
    omega, theta_p, theta_s = PAPER_VT[k]
    params = role_params(VTParams(omega=omega, theta_p=theta_p, theta_s=theta_s), role)
    if signature is None:
        signature = matlab_signature(k, matlab_dir) if matlab_dir else builtin_signature(k)
    return VirtualTrainerSpec(name=f"VT{k}", params=params, signature=signature, role=role)


def group(
    name: str = "validation",
    *,
    role: str = "joint_improviser",
    matlab_dir: str | Path | None = None,
) -> list[VirtualTrainerSpec]:
    """A named group of paper VTs (``"training"``, ``"validation"`` or ``"all"``), or a
    members list as :func:`parse_members` reads it (``"1*2,2*2,3*2,5*3,6*3,7*3,4"``: a
    group of 16, the target last).

    Examples
    --------
    >>> [vt.name for vt in group("validation")]
    ['VT5', 'VT6', 'VT7', 'VT4']
    >>> [vt.name for vt in group("5,6*2,4")]
    ['VT5', 'VT6', 'VT6', 'VT4']
    """
    return [paper_vt(k, role=role, matlab_dir=matlab_dir) for k in group_members(name)]


def group_members(name: str) -> tuple[int, ...]:
    """The VT numbers of :func:`group` ``name`` (a preset or a members list)."""
    if name in GROUPS:
        return GROUPS[name]
    if "," not in name:
        raise CyberplayerError(
            f"unknown group preset {name!r}; choose one of {', '.join(sorted(GROUPS))} or "
            "give a members list such as 5,6,7,4"
        )
    return parse_members(name)


def parse_vt(text: str) -> int:
    """``"VT4"``, ``"vt4"`` or ``"4"`` -> 4; a one-line error for anything else."""
    s = text.strip().upper().removeprefix("VT")
    if not is_decimal(s) or int(s) not in PAPER_VT:
        raise CyberplayerError(f"unknown virtual trainer {text.strip()!r} (the paper has VT1..VT7)")
    return int(s)


def signature_positions(key: str, members: Sequence[int], *, context: str) -> list[int]:
    """The positions in ``members`` that a signature option's ``key`` gives a signature:
    ``"VTk"`` (or ``"k"``) every copy of VT k, ``"#i"`` the i-th member of the list alone
    (1-based, so that one group can hold as many people as members). ``context`` opens
    the one-line error for a VT not in the group or a position outside it.

    >>> signature_positions("VT6", (5, 6, 6, 4), context="--signature")
    [1, 2]
    >>> signature_positions("#3", (5, 6, 6, 4), context="--signature")
    [2]
    """
    key = key.strip()
    if key.startswith("#"):
        s = key[1:]
        if not is_decimal(s) or not 1 <= int(s) <= len(members):
            raise CyberplayerError(
                f"{context}: member {key!r} is not in the group of "
                f"{len(members)} (give #1..#{len(members)})"
            )
        return [int(s) - 1]
    k = parse_vt(key)
    positions = [i for i, m in enumerate(members) if m == k]
    if not positions:
        raise CyberplayerError(f"{context}: VT{k} is not in the group")
    return positions


def neighbour_positions(key: str, members: Sequence[int], *, context: str) -> list[int]:
    """:func:`signature_positions` without the target (the last member)."""
    return [i for i in signature_positions(key, members, context=context) if i < len(members) - 1]


def parse_members(text: str) -> tuple[int, ...]:
    """Parse a comma-separated list of VT numbers or names, ``"5,6,7,4"`` or ``"VT5,VT4"``;
    ``VTk*N`` stands for ``N`` copies (``"1*500,4*500"``: a population of 1000).

    >>> parse_members("5,VT6*2,4")
    (5, 6, 6, 4)
    """
    out: tuple[int, ...] = ()
    for item in text.split(","):
        name, star, count = item.partition("*")
        digits = count.strip()
        # ASCII digits only ('²' is a digit to str.isdigit but not to int), and few enough
        # that the count is a group size, not an overflow.
        if star and not (is_decimal(digits) and len(digits) <= 9 and int(digits) >= 1):
            raise CyberplayerError(
                f"--members item {item.strip()!r}: the count after '*' must be a positive "
                "integer below 10**9"
            )
        out += (parse_vt(name),) * (int(count) if star else 1)
    if len(out) < 2:
        raise CyberplayerError(f"a group needs at least two players, got {text!r}")
    return out
