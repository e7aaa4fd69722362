"""Progress bars: one place decides when they show (stderr, a terminal, ``--no-progress``)."""

from __future__ import annotations

from typing import Any


def bar(total: int, desc: str, unit: str, progress: bool | None = None, **kwargs: Any) -> Any:
    """A tqdm bar on stderr.

    ``progress``: True always shows it, False never, None only when stderr is a terminal
    (the command line's default; ``--no-progress`` gives False).
    """
    from tqdm.auto import tqdm

    disable = {True: False, False: True, None: None}[progress]
    return tqdm(total=total, desc=desc, unit=unit, disable=disable, **kwargs)
