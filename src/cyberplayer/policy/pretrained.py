"""The cyber players shipped with the package."""

from __future__ import annotations

from pathlib import Path

from cyberplayer.core.errors import CyberplayerError

#: The shipped cyber players, one per coupling (docs/method.md, "Shadow mode and closed
#: loop"): in shadow mode (the paper's validation protocol: nobody follows the CP) a
#: faithful copy of VT4 lags VT4, and the anticipation that fixes that makes a CP lead when
#: its neighbours follow it (closed loop, as in play with people).
PRETRAINED = {"shadow": "pretrained_cp.pt", "closed_loop": "pretrained_cp_closed_loop.pt"}


def pretrained_policy_path(mode: str = "shadow") -> Path:
    """Path of the pretrained cyber player shipped for ``mode`` (``shadow``/``closed_loop``)."""
    if mode not in PRETRAINED:
        raise CyberplayerError(f"unknown mode {mode!r}; choose one of {', '.join(PRETRAINED)}")
    return Path(__file__).resolve().parent.parent / "data" / PRETRAINED[mode]
