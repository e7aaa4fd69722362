"""Precomputed motor-signature samples for a cyber player run outside Python (a browser).

A signature-driven CP observes, after its ``4N`` neighbour values, one signature
velocity: an independent draw from its target's motor signature model, seen
``signature_lead`` samples ahead (:func:`cyberplayer.game.engine.signature_ahead`). A
client without this package cannot draw one, so ``cyberplayer export --signature-samples
FILE`` writes ``trials`` draws of the velocity series to a JSON file (docs/browser.md):

.. code-block:: json

    {"format": "cyberplayer-signature-samples", "version": 1, "signature": "VT4",
     "dt": 0.03, "duration_s": 60.0, "seed": 0, "lead": 4, "units": "units/s",
     "velocity": [[...2010 numbers...], ...]}

Trial ``j`` is ``signature.generate(duration_s, rng_j)`` with ``rng_j`` the ``j``-th
child spawned from ``numpy.random.default_rng(seed)``; the series are stored as drawn
(not looked ahead), and the client applies the lead: the input at step ``k`` is
``velocity[j][min(k + lead, n - 1)]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.signature import Signature

__all__ = [
    "SAMPLES_FORMAT",
    "draw_signature_velocities",
    "signature_samples",
    "write_signature_samples",
]

#: The ``format`` tag of the file.
SAMPLES_FORMAT = "cyberplayer-signature-samples"
#: Bounds of the number of trials and of their duration (s): a file of at most ~30 MB.
MAX_TRIALS, MAX_DURATION_S = 100, 600.0


def draw_signature_velocities(
    signature: Signature, trials: int, duration_s: float, seed: int
) -> NDArray[np.float64]:
    """``trials`` velocity series of ``signature``, shape ``(trials, n_steps(duration_s))``:
    trial ``j`` drawn with the ``j``-th child of ``default_rng(seed)``."""
    if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= MAX_TRIALS:
        raise CyberplayerError(f"signature trials must be a whole number in 1..{MAX_TRIALS}")
    if not 1.0 <= duration_s <= MAX_DURATION_S:
        raise CyberplayerError(
            f"signature duration must be in [1, {MAX_DURATION_S:g}] s, got {duration_s:g}"
        )
    children = np.random.default_rng(seed).spawn(trials)
    return np.stack([signature.generate(duration_s, rng)[1] for rng in children])


def signature_samples(
    signature: Signature, trials: int, duration_s: float, seed: int, lead: int
) -> dict[str, Any]:
    """The JSON document of the module docstring (JSON-ready)."""
    velocity = draw_signature_velocities(signature, trials, duration_s, seed)
    return {
        "format": SAMPLES_FORMAT,
        "version": 1,
        "signature": signature.name,
        "dt": DT,
        "duration_s": float(duration_s),
        "seed": int(seed),
        "lead": int(lead),
        "units": "units/s",
        "velocity": velocity.tolist(),
    }


def write_signature_samples(path: str | Path, samples: dict[str, Any]) -> None:
    """Write :func:`signature_samples` compactly (one line; Python's shortest repr of
    each float64, which a JavaScript ``JSON.parse`` reads back to the same double)."""
    import json

    from cyberplayer.io.files import atomic_write_text

    atomic_write_text(path, json.dumps(samples, separators=(",", ":"), allow_nan=False) + "\n")
