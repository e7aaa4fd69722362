"""Large populations: one 60 s trial of 1000 and of 10,000 virtual trainers on sparse
Erdos-Renyi graphs (mean degree about 10), simulation time and peak memory.

Each size runs in a fresh process (its own peak resident memory; the compiled kernels come
from Numba's cache, and a short warm-up run precedes the timed one). The members cycle
through the seven built-in VTs. Targets: 1000 VTs in at most 3 s (20x real time), 10,000
in at most 60 s, memory linear in agents x samples.
"""

from __future__ import annotations

import json
import subprocess
import sys

_CHILD = """
import json, resource, sys, time
from cyberplayer import presets
from cyberplayer.game.simulation import simulate
n, p, duration = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
members = [presets.paper_vt(1 + i % 7) for i in range(n)]
simulate(members[:300], duration_s=1.0, topology="erdos-renyi", topology_options={"p": 0.05})
t0 = time.perf_counter()
res = simulate(members, duration_s=duration, topology="erdos-renyi",
               topology_options={"p": p}, seed=1)
wall = time.perf_counter() - t0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"wall": wall, "rss": rss, "samples": res.x.shape[2],
                  "edges": int(res.graphs[0].nnz // 2)}))
"""


def _run(n: int, p: float, duration: float) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(n), str(p), str(duration)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def run(quick: bool = False) -> dict[str, float]:
    duration = 10.0 if quick else 60.0
    out: dict[str, float] = {}
    per_sample = []
    for n, p in ((1000, 0.01), (10_000, 0.001)):
        r = _run(n, p, duration)
        tag = f"population_{n}_vts_{duration:g}s"
        out[f"{tag}_wall_s"] = r["wall"]
        out[f"{tag}_realtime_factor"] = duration / r["wall"]
        out[f"{tag}_us_per_agent_step"] = r["wall"] / (n * (r["samples"] - 1)) * 1e6
        out[f"{tag}_peak_rss_mb"] = r["rss"] / 1e6
        per_sample.append(r["rss"] / (n * r["samples"]))
    # Linear memory: bytes per agent-sample of the two sizes (the larger one also carries
    # the interpreter and libraries, ~200 MB, spread over 10x more agent-samples).
    out["population_bytes_per_agent_sample_1000"] = per_sample[0]
    out["population_bytes_per_agent_sample_10000"] = per_sample[1]
    return out
