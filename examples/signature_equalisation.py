"""How well fitted signatures carry each mirror-game person's kinematics, with and without
the spectral equalisation of ``fit_signature`` (docs/lab/experiments.md, "A CP for a
fast mover", section 1)::

    python examples/signature_equalisation.py ../shared/reference-data/mirrorgame

For each of the 18 recordings: position sd, velocity sd and mean frequency of ten
generated minutes against the recording's (2 Hz low-pass first, as in
``examples/vt_fit_probe.py``), as relative errors, for the plain and the equalised fit.
About 10 s in all.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from vt_fit_probe import kinematic_features

from cyberplayer.game.signature.fit import fit_signature, read_recordings


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="folder with reference1.mat and reference2.mat")
    ap.add_argument("--minutes", type=int, default=10)
    args = ap.parse_args()
    print("recording | velocity sd | plain: position, velocity, frequency | equalised: same")
    for name in ("reference1.mat", "reference2.mat"):
        for k in range(9):
            recs = read_recordings(args.folder / name, index=k)
            person = kinematic_features(recs[0].position)
            row = []
            for equalise in (False, True):
                sig = fit_signature(recs, seed=0, equalise=equalise).signature
                rng = np.random.default_rng(12345)
                x = np.stack([sig.generate(60.0, rng)[0] for _ in range(args.minutes)])
                f = kinematic_features(x)
                row += [
                    f[key] / person[key] - 1
                    for key in ("position_sd", "velocity_sd", "frequency_hz")
                ]
            cells = " ".join(f"{r:+.0%}" for r in row)
            print(f"{name}@{k} | {person['velocity_sd']:.3f} | {cells}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
