"""Up-front size checks: refuse work that cannot fit in memory, with the estimate.

A run that would fail after minutes, or push the machine into swap, is refused before it
starts with one line naming what it would need and what the machine has.
"""

from __future__ import annotations

import os
import resource

from cyberplayer.core.errors import CyberplayerError

#: Share of the available memory one run may plan to use.
MEMORY_SHARE = 0.8


def available_memory() -> int:
    """Bytes this process can still allocate: the smaller of the system's available
    memory (``MemAvailable``) and the address-space limit (``ulimit -v``)."""
    avail = None
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        avail = min(avail, soft)
    return int(avail)


def human_bytes(n: float) -> str:
    """``1536`` -> ``'1.5 KiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def require_memory(nbytes: float, what: str) -> None:
    """Raise :class:`CyberplayerError` if ``nbytes`` exceed the share of memory a run may use.

    >>> require_memory(1024, "a small thing")
    >>> require_memory(1e20, "a huge thing")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    cyberplayer.core.errors.CyberplayerError: a huge thing needs about 8.88e+04 PiB of memory; ...
    """
    avail = available_memory()
    if nbytes > MEMORY_SHARE * avail:
        raise CyberplayerError(
            f"{what} needs about {human_bytes(nbytes)} of memory; "
            f"{human_bytes(avail)} is available (ask for less)"
        )


#: Most cells a sweep spec may expand to (each trains and assesses a cyber player: far
#: beyond what any machine runs, while a spec of that size is still checked in seconds).
MAX_SWEEP_CELLS = 100_000

#: Most trials one room of a live protocol may plan (a session of 10,000 trials of even
#: 10 s is more than a day of play).
MAX_PROTOCOL_TRIALS = 10_000


def require_count(count: int, limit: int, what: str) -> None:
    """Raise :class:`CyberplayerError` if ``count`` exceeds ``limit``: one line naming both.

    >>> require_count(3, 10, "cells")
    >>> require_count(11, 10, "a sweep's cells")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    cyberplayer.core.errors.CyberplayerError: a sweep's cells: 11 is more than the limit of 10...
    """
    if count > limit:
        raise CyberplayerError(f"{what}: {count:,} is more than the limit of {limit:,}")
