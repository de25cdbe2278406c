"""Link impairments: loss, Gilbert-Elliott outages, delay, jitter, duplication and reordering.

:class:`Impairment` is one direction of one link: a pure, seeded object. Feed it packets with the
time they were sent (:meth:`Impairment.push`), ask it for the packets due by a time
(:meth:`Impairment.pop_due`). It never reads a clock: the caller decides what time means. The
simulator (:mod:`sim.server`) and the relay (:mod:`sim.netem`) both feed it SIMULATED seconds, so a
run at ``--speedup K`` sees the same delays and outages in vehicle time (and the same flight) as a
run in real time. Packets are whatever the caller passes (the simulator passes UDP datagrams, each
holding one or more MAVLink frames: loss hits a datagram, as on a real network).

Model, per packet, in this order:

1. **Outage** (``burst_loss_mean_s`` > 0): a two-state Markov chain in continuous time, the
   time-based form of the Gilbert-Elliott channel. The good state lasts an exponential time with
   mean ``burst_every_s``, the bad state (an outage) an exponential time with mean
   ``burst_loss_mean_s``; every packet sent during an outage is lost. The chain is an
   :class:`OutageChain` that both directions of a link share (a dead radio is dead both ways).
2. **Loss** (``loss``): independent drop with that probability (good state).
3. **Delay** (``delay_ms`` +- ``jitter_ms``): each packet waits ``delay + U(-jitter, +jitter)``
   (clipped at 0). Jitter alone never reorders: a packet is never released before the one sent
   before it (a FIFO link whose latency varies).
4. **Duplicate** (``duplicate``): with that probability the packet is released twice, back to back.
5. **Reorder** (``reorder``): with that probability the packet swaps places with the next one
   sent in this direction (it is held and released right after it). A held packet with no
   follower within ``REORDER_MAX_HOLD_S`` is released in order (not counted as reordered).

Counters (:attr:`Impairment.counters`): ``packets`` in, ``dropped`` (``dropped_loss`` +
``dropped_outage``), ``duplicated``, ``reordered``, ``delayed`` (released later than sent),
``delivered`` (out, duplicates included).

Resolution: a packet is released at the first :meth:`pop_due` call at or after its due time; the
simulator calls it once per physics chunk (10 ms of simulated time by default), so delays are
rounded up to that step.
"""

from __future__ import annotations

import argparse
import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

REORDER_MAX_HOLD_S = 0.2  # a packet picked for reordering waits at most this long for a follower


@dataclass(frozen=True)
class ImpairmentSpec:
    """What a link does to packets (all off by default). Times in seconds / milliseconds of simulated time."""

    loss: float = 0.0  # independent drop probability per packet, each direction
    burst_loss_mean_s: float = 0.0  # mean outage length (0: no outages)
    burst_every_s: float = 30.0  # mean time between outages (good-state sojourn)
    delay_ms: float = 0.0  # one-way delay
    jitter_ms: float = 0.0  # uniform +- spread around delay_ms
    duplicate: float = 0.0  # probability a packet arrives twice
    reorder: float = 0.0  # probability a packet swaps places with the next one

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{f.name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        for name in ("loss", "duplicate", "reorder"):
            if getattr(self, name) > 1.0:
                raise ValueError(f"{name} is a probability in [0, 1], got {getattr(self, name)}")
        if self.burst_loss_mean_s > 0 and self.burst_every_s <= 0:
            raise ValueError("burst_every_s must be > 0 when burst_loss_mean_s is set")

    @property
    def active(self) -> bool:
        return any((self.loss, self.burst_loss_mean_s, self.delay_ms, self.jitter_ms, self.duplicate,
                    self.reorder))

    def describe(self) -> str:
        parts = []
        if self.loss:
            parts.append(f"loss {self.loss:g}")
        if self.burst_loss_mean_s:
            parts.append(f"outages {self.burst_loss_mean_s:g} s every {self.burst_every_s:g} s (means)")
        if self.delay_ms:
            parts.append(f"delay {self.delay_ms:g} ms" + (f" +- {self.jitter_ms:g}" if self.jitter_ms else ""))
        if self.duplicate:
            parts.append(f"duplicate {self.duplicate:g}")
        if self.reorder:
            parts.append(f"reorder {self.reorder:g}")
        return ", ".join(parts) if parts else "none"


class OutageChain:
    """The good/bad state of a link over (simulated) time; see the module docstring, item 1.

    Queried with non-decreasing times (an earlier time than the last one gets the current state).
    ``outages`` counts the outages entered, ``outage_s`` their total length so far.
    """

    def __init__(self, mean_outage_s: float, mean_between_s: float, rng: np.random.Generator) -> None:
        if not (mean_outage_s > 0 and mean_between_s > 0):
            raise ValueError("outage and between means must be > 0")
        self.mean_outage_s = float(mean_outage_s)
        self.mean_between_s = float(mean_between_s)
        self.rng = rng
        self.bad = False
        self.t = 0.0
        self.next_switch_t = float(rng.exponential(self.mean_between_s))
        self.outages = 0
        self.outage_s = 0.0

    def in_outage(self, t_s: float) -> bool:
        while t_s >= self.next_switch_t:
            start = self.next_switch_t
            self.bad = not self.bad
            mean = self.mean_outage_s if self.bad else self.mean_between_s
            self.next_switch_t = start + float(self.rng.exponential(mean))
            if self.bad:
                self.outages += 1
                self.outage_s += self.next_switch_t - start
        self.t = max(self.t, t_s)
        return self.bad


COUNTER_NAMES = ("packets", "dropped", "dropped_loss", "dropped_outage", "duplicated", "reordered", "delayed",
                 "delivered")


class Impairment:
    """One direction of an impaired link (pure and seeded; see the module docstring).

    ``seed`` is anything :func:`numpy.random.default_rng` takes (e.g. ``[seed, vehicle, direction]``).
    ``outages`` lets two directions share one :class:`OutageChain`; by default each direction has
    its own when the spec asks for outages.
    """

    def __init__(self, spec: ImpairmentSpec, seed: Any = 0, outages: OutageChain | None = None) -> None:
        self.spec = spec
        self.rng = np.random.default_rng(seed)
        if outages is None and spec.burst_loss_mean_s > 0:
            sub = np.random.default_rng(int(self.rng.integers(2**62)))
            outages = OutageChain(spec.burst_loss_mean_s, spec.burst_every_s, sub)
        self.outages = outages
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        self._heap: list[tuple[float, int, Any]] = []  # (due, order, packet)
        self._order = 0
        self._last_due = -math.inf
        self._held: tuple[float, Any] | None = None  # (sent at, packet) waiting for a follower
        self._delay_s = spec.delay_ms / 1000.0
        self._jitter_s = spec.jitter_ms / 1000.0

    def __len__(self) -> int:
        """Packets inside the link (not yet released)."""
        return len(self._heap) + (self._held is not None)

    def _queue(self, due: float, packet: Any) -> None:
        heapq.heappush(self._heap, (due, self._order, packet))
        self._order += 1

    def push(self, t_s: float, packet: Any) -> None:
        """A packet enters the link at time ``t_s`` (non-decreasing from call to call)."""
        c = self.counters
        c["packets"] += 1
        sp = self.spec
        rng = self.rng
        if self.outages is not None and self.outages.in_outage(t_s):
            c["dropped"] += 1
            c["dropped_outage"] += 1
            return
        if sp.loss and rng.random() < sp.loss:
            c["dropped"] += 1
            c["dropped_loss"] += 1
            return
        delay = self._delay_s
        if self._jitter_s:
            delay += float(rng.uniform(-self._jitter_s, self._jitter_s))
        due = max(t_s + max(delay, 0.0), self._last_due)  # FIFO: jitter never reorders
        self._last_due = due
        copies = 2 if sp.duplicate and rng.random() < sp.duplicate else 1
        if copies == 2:
            c["duplicated"] += 1
        if due > t_s:
            c["delayed"] += copies
        held = self._held
        if held is not None:
            # the held packet goes right after this one: a swap
            self._held = None
            for _ in range(copies):
                self._queue(due, packet)
            self._queue(due, held[1])
            c["reordered"] += 1
            return
        if sp.reorder and rng.random() < sp.reorder:
            self._held = (t_s, packet)
            if copies == 2:
                self._queue(due, packet)
            return
        for _ in range(copies):
            self._queue(due, packet)

    def pop_due(self, t_s: float) -> list[Any]:
        """Every packet due at or before ``t_s``, in release order."""
        held = self._held
        if held is not None and t_s - held[0] >= REORDER_MAX_HOLD_S:
            self._held = None
            due = max(held[0] + self._delay_s, self._last_due)
            self._last_due = due
            self._queue(due, held[1])
        heap = self._heap
        out = []
        while heap and heap[0][0] <= t_s + 1e-12:
            out.append(heapq.heappop(heap)[2])
        self.counters["delivered"] += len(out)
        return out

    def next_due_s(self) -> float | None:
        """When the next packet is due (None: the link is empty); a held packet counts at its hold limit."""
        times = []
        if self._heap:
            times.append(self._heap[0][0])
        if self._held is not None:
            times.append(self._held[0] + REORDER_MAX_HOLD_S)
        return min(times) if times else None


def link_pair(spec: ImpairmentSpec, seed: Sequence[int]) -> tuple[Impairment, Impairment]:
    """(uplink, downlink) of one link, seeded from ``seed`` + direction, sharing one outage chain."""
    seed = [int(s) for s in seed]
    chain = None
    if spec.burst_loss_mean_s > 0:
        chain = OutageChain(spec.burst_loss_mean_s, spec.burst_every_s, np.random.default_rng(seed + [2]))
    return Impairment(spec, seed + [0], chain), Impairment(spec, seed + [1], chain)


def sum_counters(parts: Sequence[dict[str, int]]) -> dict[str, int]:
    out = dict.fromkeys(COUNTER_NAMES, 0)
    for p in parts:
        for k in COUNTER_NAMES:
            out[k] += p.get(k, 0)
    return out


# ------------------------------------------------------------------------------------------ CLI
def add_impairment_arguments(parser: argparse.ArgumentParser, *, what: str = "link") -> None:
    """The impairment flags shared by ``formation sim`` and ``formation netem``."""
    g = parser.add_argument_group("link impairments (simulated time; seeded by --seed)")
    g.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help=f"drop each packet with probability P, both directions of every {what} (default 0)")
    g.add_argument("--burst-loss-s", type=float, default=0.0, metavar="MEAN_S",
                   help="Gilbert-Elliott outages: the link goes dead for an exponential time with this mean "
                        "(simulated s; default 0: off)")
    g.add_argument("--burst-every-s", type=float, default=30.0, metavar="MEAN_S",
                   help="mean time between outages, simulated s (default 30)")
    g.add_argument("--delay-ms", type=float, default=0.0, metavar="MS", help="one-way delay, simulated ms (default 0)")
    g.add_argument("--jitter-ms", type=float, default=0.0, metavar="MS",
                   help="uniform +- spread of the delay, ms (clipped at 0 delay); keeps packet order (default 0)")
    g.add_argument("--duplicate", type=float, default=0.0, metavar="P",
                   help="deliver a packet twice with probability P (default 0)")
    g.add_argument("--reorder", type=float, default=0.0, metavar="P",
                   help="swap a packet with the next one with probability P (default 0)")


def spec_from_args(args: argparse.Namespace) -> ImpairmentSpec:
    """The ImpairmentSpec of parsed flags (ValueError naming the flag)."""
    flags = {"loss": "--loss", "burst_loss_mean_s": "--burst-loss-s", "burst_every_s": "--burst-every-s",
             "delay_ms": "--delay-ms", "jitter_ms": "--jitter-ms", "duplicate": "--duplicate",
             "reorder": "--reorder"}
    values = {"loss": args.loss, "burst_loss_mean_s": args.burst_loss_s, "burst_every_s": args.burst_every_s,
              "delay_ms": args.delay_ms, "jitter_ms": args.jitter_ms, "duplicate": args.duplicate,
              "reorder": args.reorder}
    for k, v in values.items():
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{flags[k]} must be a finite number >= 0, got {v}")
    for k in ("loss", "duplicate", "reorder"):
        if values[k] > 1:
            raise ValueError(f"{flags[k]} is a probability in [0, 1], got {values[k]}")
    if values["burst_loss_mean_s"] > 0 and values["burst_every_s"] <= 0:
        raise ValueError("--burst-every-s must be > 0 with --burst-loss-s")
    return ImpairmentSpec(**values)
