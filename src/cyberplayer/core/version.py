"""The installed package's version (recorded in every output's provenance)."""

from __future__ import annotations

import os
import sys

_NAME = "cyberplayer"


def _metadata_version(entries: list[str]) -> str | None:
    """The ``Version:`` of the first ``cyberplayer-*.dist-info/METADATA`` on ``entries``
    (the search path, in order), read as plain text: what :func:`importlib.metadata.version`
    finds, without importing :mod:`importlib.metadata` (a tenth of a second, paid by every
    ``cyberplayer --help``). None: not found there."""
    for entry in entries:
        try:
            names = sorted(os.listdir(entry or "."))
        except OSError:
            continue
        for name in names:
            rest = name.removeprefix(f"{_NAME}-")
            if rest != name and rest[:1].isdigit() and name.endswith(".dist-info"):
                try:
                    with open(os.path.join(entry or ".", name, "METADATA"), encoding="utf-8") as f:
                        for line in f:
                            if line.startswith("Version:"):
                                return line.partition(":")[2].strip()
                            if not line.strip():  # the end of the headers
                                break
                except OSError:
                    continue
    return None


def _version() -> str:
    found = _metadata_version(sys.path)
    if found is not None:
        return found
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(_NAME)
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "0.0.0+unknown"


__version__ = _version()
