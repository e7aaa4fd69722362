"""Fidelity of fitted Markov-chain signatures on the 18 mirror-game recordings.

The issue's acceptance figures: how many of the 18 models generate a velocity
distribution closer (1-D Wasserstein) to their own recording than the median of the
other 17, and the mean own-distance against the recordings' natural variability (mean
distance between the two halves of each recording).
"""

from __future__ import annotations

from pathlib import Path

from cyberplayer.evaluation.plots import plot_distance_matrix
from cyberplayer.game.signature.fit import fidelity_check

MIRRORGAME = Path(__file__).resolve().parents[1].parent / "shared" / "reference-data" / "mirrorgame"


def run(quick: bool = False) -> dict[str, float]:
    if not (MIRRORGAME / "reference1.mat").is_file():
        print(f"signature_fit: skipped (no data in {MIRRORGAME})")
        return {}
    res = fidelity_check(MIRRORGAME, duration_s=60.0 if quick else 180.0, seed=0)
    out = Path(__file__).resolve().parents[1] / "bench-output"
    out.mkdir(exist_ok=True)
    fig = out / "signature_fidelity.png"
    plot_distance_matrix(res["matrix"], res["labels"], fig)
    print(f"signature_fit: distance matrix (rows: models, columns: recordings) -> {fig}")
    print(
        f"signature_fit: {res['n_pass']}/{res['n']} recordings closer to their own model; "
        f"mean own distance {res['mean_own']:.4f} vs natural variability "
        f"{res['natural']:.4f} (limit {2 * res['natural']:.4f})"
    )
    return {
        "signature_fit_n_pass_of_18": float(res["n_pass"]),
        "signature_fit_mean_own_distance": res["mean_own"],
        "signature_fit_natural_variability": res["natural"],
        "signature_fit_own_over_natural": res["mean_own"] / res["natural"],
        "signature_fit_seconds_per_recording": res["fit_seconds"] / res["n"],
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value:.6g}")
