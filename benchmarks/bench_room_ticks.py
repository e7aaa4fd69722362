"""The ticks of many rooms in one process, without sockets: what a worker's rooms cost.

R rooms (4 people sending a sine wave + the shipped closed-loop CP + VT5 on a ring,
recording on, frames queued for the 4 clients and dropped after each loop as a sender
would take them) are ticked one after the other in one loop, as one worker's event loop
ticks its rooms every 0.03 s. Reported (``name: value``): the CPU of one loop over every
room (median and p99, ms: it must stay well under the 30 ms tick for the rooms to keep
time), per room, and the CP decision per tick (the policy's forward pass and actuator,
timed by the room as ``stats`` reports it) p50/p99 over every room. The loop runs flat
out, so a decision's p99 includes the times this process was descheduled by others.

    .venv/bin/python benchmarks/bench_room_ticks.py --rooms 25
"""

from __future__ import annotations

import argparse
import asyncio
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HUMANS = 4


def _drain(queue: Any) -> None:
    """Empty a client's queue: a deque, or the ``asyncio.Queue`` of the code before session
    18 (so that this file measures that code too, for a comparison at the same load)."""
    if hasattr(queue, "get_nowait"):
        while not queue.empty():
            queue.get_nowait()
    else:
        queue.clear()


def rooms_loop(rooms: int, loops: int) -> dict[str, float]:
    """Tick ``rooms`` rooms ``loops`` times (after 50 to warm up); the figures above."""
    import cyberplayer
    from cyberplayer.app.live.game import LiveConfig
    from cyberplayer.app.live.room import Client, Room

    async def main() -> dict[str, float]:
        policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path("closed_loop"))
        with tempfile.TemporaryDirectory() as tmp:
            made = []
            for r in range(rooms):
                config = LiveConfig(
                    humans=HUMANS,
                    cp=1,
                    vt=1,
                    topology="ring",
                    duration_s=600.0,
                    seed=r,
                    record=Path(tmp) / f"r{r}",
                    room=f"r{r}",
                    auto_start=False,
                )
                room = Room(config, policy)
                g = room.game
                for s in g.humans:
                    room.attach(s, Client(None, g.stats[s], room.server_now))  # type: ignore[arg-type]
                room.phase = "running"
                room.history, room.stand_in = [g.x.copy()], [g.stand_in()]
                made.append(room)
            spent = []
            for k in range(50 + loops):
                t0 = time.process_time()
                for r, room in enumerate(made):
                    g = room.game
                    for s in g.humans:
                        g.set_input(s, 0.3 * math.sin(0.05 * k + s + r))
                    room.tick(time.monotonic())
                spent.append(time.process_time() - t0)
                for room in made:
                    for client in room.players.values():
                        _drain(client.queue)
            for room in made:
                assert room.recorder is not None
                room.recorder.close()
        cpu = 1e3 * np.array(spent[50:])
        # the decisions of the measured loops only
        dec = 1e3 * np.concatenate([np.array(r.game.decision_s)[50:] for r in made])
        return {
            f"room_ticks_{rooms}_loop_cpu_median_ms": float(np.median(cpu)),
            f"room_ticks_{rooms}_loop_cpu_p99_ms": float(np.percentile(cpu, 99)),
            f"room_ticks_{rooms}_per_room_cpu_ms": float(np.median(cpu) / rooms),
            f"room_ticks_{rooms}_cp_decision_p50_ms": float(np.percentile(dec, 50)),
            f"room_ticks_{rooms}_cp_decision_p99_ms": float(np.percentile(dec, 99)),
        }

    return asyncio.run(main())


def run(quick: bool = False, rooms: int | None = None) -> dict[str, float]:
    """The figures for ``rooms`` rooms (default 25, one worker's half of 50; 5 quick)."""
    rooms = rooms if rooms is not None else (5 if quick else 25)
    return rooms_loop(rooms, 100 if quick else 600)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rooms", type=int, default=None, help="default 25")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    for key, value in run(a.quick, a.rooms).items():
        print(f"{key}: {value:.6g}")
