"""Clock offsets and latencies of the live server's clients (NTP-style ping-pong).

The server sends every timed human client (one whose position messages carry their send
time, ``{"x": ..., "t": <its clock>}``) ``{"type": "ping", "s": <server time>}`` every
:data:`PING_EVERY_S` while the room runs, after a first burst of :data:`PING_BURST` pings
(clients that send no ``t`` get no pings); the client answers at once with
``{"type": "pong", "s": <the same>, "c": <its clock>}``. With the server's send time
:math:`s_0`, the client's clock :math:`c` and the server's receive time :math:`s_1`, one
exchange gives

.. math::

    \\mathrm{rtt} = s_1 - s_0, \\qquad \\theta = c - \\frac{s_0 + s_1}{2},

the round trip and the client's clock offset (client minus server, exact when the two
directions take equally long). Of the last :data:`FILTER_SIZE` exchanges the one with the
shortest round trip is kept (NTP's clock filter: the least queued exchange has the least
asymmetry). A position message carrying the client's send time :math:`c_m` is then
placed on the server's clock at :math:`c_m - \\theta`; its one-way latency is the server's
receive time minus that.

References
----------
D. L. Mills, "Internet time synchronization: the Network Time Protocol", IEEE Trans.
Commun. 39(10), 1482-1493 (1991), doi:10.1109/26.103043.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Seconds between two pings of a client.
PING_EVERY_S = 1.0
#: The first pings of a connection, and the seconds between them: a burst, as NTP's
#: ``iburst``, so that the offset rests on several exchanges before the first samples (one
#: exchange delayed on a busy server once put latencies 0.13 s off for a whole trial).
PING_BURST = 4
PING_BURST_EVERY_S = 0.1
#: Exchanges of which the shortest round trip gives the offset.
FILTER_SIZE = 8
#: One-way latencies kept per client for the summary's percentiles.
LATENCY_KEEP = 200_000


def percentiles_ms(values: Any) -> dict[str, float | None]:
    """``p50``, ``p95``, ``p99`` and ``max`` of ``values`` (seconds) in milliseconds.

    >>> percentiles_ms([0.01, 0.02, 0.03])["p50_ms"]
    20.0
    >>> percentiles_ms([])["p99_ms"] is None
    True
    """
    a = np.asarray(list(values), dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"p50_ms": None, "p95_ms": None, "p99_ms": None, "max_ms": None}
    p = np.percentile(a, [50, 95, 99]) * 1e3
    return {
        "p50_ms": round(float(p[0]), 3),
        "p95_ms": round(float(p[1]), 3),
        "p99_ms": round(float(p[2]), 3),
        "max_ms": round(float(a.max() * 1e3), 3),
    }


def finite_number(value: Any) -> float | None:
    """``value`` as a float if a client sent a finite number (JSON int or float, not a
    boolean); None otherwise, a 400-digit integer beyond float included."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


@dataclass
class ClientClock:
    """The clock of one client: offset to the server's clock and its latencies.

    Times are seconds: server times on the server's clock (``server_now``), client times on
    the client's own (``performance.now() / 1000`` in the browser).
    """

    exchanges: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=FILTER_SIZE))
    offset: float | None = None  # client minus server, s
    rtt: float | None = None  # round trip of the exchange in use, s
    pings: int = 0
    pongs: int = 0
    latencies: deque[float] = field(default_factory=lambda: deque(maxlen=LATENCY_KEEP))
    last_sent: float = math.nan  # server time the latest position message was sent at
    last_latency: float = math.nan
    timed: bool = False  # the client sends its send times (and answers pings)
    last_ping: float = -math.inf  # server time of the latest ping
    burst: int = PING_BURST  # pings left of the connection's initial burst

    def ping_due(self, now: float) -> bool:
        """Whether a ping goes out at server time ``now`` (counted if so): timed clients
        only, :data:`PING_BURST_EVERY_S` apart during the connection's burst, then
        :data:`PING_EVERY_S`."""
        every = PING_BURST_EVERY_S if self.burst > 0 else PING_EVERY_S
        if not self.timed or now - self.last_ping < every:
            return False
        self.last_ping, self.pings, self.burst = now, self.pings + 1, max(self.burst - 1, 0)
        return True

    def new_connection(self) -> None:
        """Another connection of the seat: another path and clock, so start afresh."""
        self.exchanges.clear()
        self.offset, self.rtt, self.timed = None, None, False
        self.last_ping, self.burst = -math.inf, PING_BURST

    def pong(self, s0: Any, c: Any, s1: float) -> bool:
        """Take the client's answer to the ping sent at ``s0``; False if it is not one."""
        s0, c = finite_number(s0), finite_number(c)
        if s0 is None or c is None or not 0 <= s1 - s0 < 60:
            return False
        rtt = s1 - s0
        self.pongs += 1
        self.exchanges.append((rtt, c - (s0 + s1) / 2))
        self.rtt, self.offset = min(self.exchanges)
        return True

    def position(self, c: Any, s1: float) -> None:
        """A position message sent at client time ``c`` (or None) received at ``s1``."""
        if c is not None:
            self.timed = True
        c = finite_number(c)
        if self.offset is None or c is None:
            self.last_sent = self.last_latency = math.nan
            return
        sent = c - self.offset
        self.last_sent, self.last_latency = sent, s1 - sent
        self.latencies.append(self.last_latency)

    def describe(self) -> dict[str, Any]:
        """Offset, round trip, exchanges and the latency percentiles (for ``summary.json``)."""
        return {
            "clock_offset_s": self.offset,
            "rtt_ms": None if self.rtt is None else round(self.rtt * 1e3, 3),
            "pings": self.pings,
            "pongs": self.pongs,
            "latency": percentiles_ms(self.latencies),
            "timed_messages": len(self.latencies),
        }
