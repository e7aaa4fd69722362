"""One TOML table of a protocol file read key by key: kinds checked, unknown keys refused.

Shared by the protocol (:mod:`.protocol`) and its ``[study]`` section (:mod:`.online`).
"""

from __future__ import annotations

import math
from typing import Any

from cyberplayer.core.errors import CyberplayerError


class Table:
    """Reads the keys of one TOML table, checking kinds; refuses keys left unread."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, dict):
            raise CyberplayerError(f"{where}: expected a table, got {data!r}")
        self.data, self.where = data, where
        self.read: set[str] = set()

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = None) -> Any:
        self.read.add(key)
        if key not in self.data:
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
            names = " or ".join(k.__name__.replace("str", "string") for k in kinds)
            raise CyberplayerError(f"{self.where}: {key} = {value!r}: expected a {names}")
        return value

    def choice(self, key: str, options: tuple[str, ...], default: str) -> str:
        value = self.get(key, str, default)
        if value not in options:
            raise CyberplayerError(
                f"{self.where}: {key} = {value!r}: choose one of {', '.join(options)}"
            )
        return str(value)

    def number(self, key: str, default: float, *, positive: bool = False) -> float:
        value = float(self.get(key, (int, float), default))
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            bound = "> 0" if positive else ">= 0"
            raise CyberplayerError(f"{self.where}: {key} = {value!r}: must be {bound}")
        return value

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.read)
        if unknown:
            raise CyberplayerError(
                f"{self.where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(self.read))})"
            )
