"""``formation netem``: a UDP relay that impairs a link (e.g. the joystick -> ground station link).

    formation netem --listen udpin:127.0.0.1:P --to udpout:127.0.0.1:Q [impairment flags] [--speedup K]

(any spelling of a UDP listener / a UDP output: ``udp://:P``, ``udpout://127.0.0.1:Q``, ...)

Datagrams arriving on P are forwarded to Q from a second socket; datagrams Q sends back to that
socket are relayed to the last sender seen on P. Both directions go through a
:class:`sim.impair.Impairment` (forward and reverse, sharing one outage chain), with the same flags
as ``formation sim`` (``--loss``, ``--burst-loss-s``, ``--burst-every-s``, ``--delay-ms``,
``--jitter-ms``, ``--duplicate``, ``--reorder``, seeded by ``--seed``).

Time: the relay has no vehicle clock, so its simulated time is wall time since start times
``--speedup``. Paired with ``formation sim --speedup K``, give the relay the same K and its delays and
outages are the same in vehicle time as the simulator's own impairments (a 50 ms delay is 50 ms of
simulated time, i.e. 50/K ms of wall time). Counters are printed at exit (Ctrl-C / SIGTERM: exit 130)
and, with ``--counters-file FILE``, appended to it as one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import selectors
import signal
import socket
import sys
import threading
import time
from typing import Any

from mavio.urls import LinkAddress, parse_url, url_type
from sim.impair import ImpairmentSpec, add_impairment_arguments, link_pair, spec_from_args

MAX_DATAGRAM = 65535
EXIT_STOPPED = 130  # the normal end: Ctrl-C or SIGTERM
LISTEN_HINT = "the relay listens on UDP"
TO_HINT = "the relay forwards over UDP"

DESCRIPTION = """\
Datagrams arriving on --listen are forwarded to --to from a second socket, and the replies relayed
back to the last sender, both directions through the same impairments as formation sim's (in
simulated time: wall time since start times --speedup)."""

EXAMPLES = (
    ("formation netem --listen udpin:127.0.0.1:14601 --to udpout:127.0.0.1:14600 --loss 0.2",
     "a lossy joystick link (send the joystick to 14601)"),
    ("formation netem --listen udp://:14601 --to udpout://127.0.0.1:14600 --delay-ms 80 --speedup 5",
     "80 ms of simulated delay, paired with formation sim --speedup 5"),
)

EXIT_CODES = (
    (2, "bad arguments (a malformed URL included), or the --listen address cannot be bound"),
    (EXIT_STOPPED, "stopped by Ctrl-C or SIGTERM (the normal end of a run)"),
)


def parse_endpoint(url: str | LinkAddress, kind: str) -> tuple[str, int]:
    """A ``udpin`` (``--listen``) or ``udpout`` (``--to``) URL in any spelling -> (host, port)
    (:class:`mavio.errors.UrlError`, a ValueError, naming the url)."""
    if isinstance(url, LinkAddress):
        url = url.text or url.canonical
    return parse_url(url, (kind,), hint=LISTEN_HINT if kind == "udpin" else TO_HINT, udp=kind).endpoint


class NetemRelay:
    """The relay (see the module docstring); ``start``/``stop`` run it in a thread, ``run`` in the foreground."""

    def __init__(self, listen: tuple[str, int], to: tuple[str, int], spec: ImpairmentSpec, *, seed: int = 0,
                 speedup: float = 1.0) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.listen_addr = listen
        self.to_addr = to
        self.spec = spec
        self.speedup = float(speedup)
        self.forward, self.reverse = link_pair(spec, [int(seed), 7])
        self.client: tuple[str, int] | None = None  # last sender on the listen socket
        self.stats = {"rx_forward": 0, "rx_reverse": 0, "tx_forward": 0, "tx_reverse": 0, "tx_errors": 0,
                      "reverse_without_client": 0}
        self._wall0 = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.a.bind(listen)
            self.b.bind((listen[0], 0))
        except OSError as exc:
            self.close()
            raise OSError(f"cannot bind UDP {listen[0]}:{listen[1]}: {exc.strerror or exc}") from None
        for s in (self.a, self.b):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.a, selectors.EVENT_READ, "a")
        self._sel.register(self.b, selectors.EVENT_READ, "b")

    @property
    def t_s(self) -> float:
        """The relay's simulated time: wall seconds since start times ``speedup``."""
        return (time.monotonic() - self._wall0) * self.speedup

    def counters(self) -> dict[str, Any]:
        return {"forward": dict(self.forward.counters), "reverse": dict(self.reverse.counters), **self.stats}

    def _recv(self, sock: socket.socket) -> list[tuple[bytes, tuple[str, int]]]:
        out = []
        for _ in range(256):
            try:
                out.append(sock.recvfrom(MAX_DATAGRAM))
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # ICMP port unreachable from the far side
        return out

    def _flush(self, t: float) -> None:
        for dg in self.forward.pop_due(t):
            self._sendto(self.b, dg, self.to_addr, "tx_forward")
        for dg in self.reverse.pop_due(t):
            if self.client is None:
                self.stats["reverse_without_client"] += 1
                continue
            self._sendto(self.a, dg, self.client, "tx_reverse")

    def _sendto(self, sock: socket.socket, dg: bytes, addr: tuple[str, int], counter: str) -> None:
        try:
            sock.sendto(dg, addr)
            self.stats[counter] += 1
        except OSError:
            self.stats["tx_errors"] += 1

    def poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` wall seconds (less when a packet falls due), relay what is due."""
        t = self.t_s
        nxt = [d for d in (self.forward.next_due_s(), self.reverse.next_due_s()) if d is not None]
        if nxt:
            timeout_s = max(0.0, min(timeout_s, (min(nxt) - t) / self.speedup))
        for key, _ in self._sel.select(timeout_s):
            sock = self.a if key.data == "a" else self.b
            for data, addr in self._recv(sock):
                t = self.t_s
                if key.data == "a":
                    self.client = addr
                    self.stats["rx_forward"] += 1
                    self.forward.push(t, data)
                else:
                    if addr != self.to_addr:
                        continue  # only the far end may answer through the relay
                    self.stats["rx_reverse"] += 1
                    self.reverse.push(t, data)
        self._flush(self.t_s)

    def run(self, stop: threading.Event | None = None) -> None:
        stop = stop if stop is not None else self._stop
        while not stop.is_set():
            self.poll(0.05)

    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name="netem", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        self.close()

    def close(self) -> None:
        if getattr(self, "_sel", None) is not None:
            self._sel.close()
            self._sel = None  # type: ignore[assignment]
        for s in (self.a, self.b):
            s.close()

    def __enter__(self) -> NetemRelay:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", required=True, metavar="URL", type=url_type(("udpin",), hint=LISTEN_HINT),
                        help="where the relay listens (e.g. udpin:127.0.0.1:14601, where the joystick sends)")
    parser.add_argument("--to", required=True, metavar="URL",
                        type=url_type(("udpout",), udp="udpout", hint=TO_HINT),
                        help="where it forwards (e.g. udpout:127.0.0.1:14600, the ground station's joystick port)")
    parser.add_argument("--speedup", type=float, default=1.0, metavar="K",
                        help="simulated seconds per wall second for delays and outages; use the simulator's "
                             "--speedup (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed for the impairments (default 0)")
    parser.add_argument("--counters-file", metavar="FILE", default=None,
                        help="append the counters as one JSON line at exit")
    add_impairment_arguments(parser, what="direction")


def run(args: argparse.Namespace) -> int:
    try:
        listen = parse_endpoint(args.listen, "udpin")
        to = parse_endpoint(args.to, "udpout")
        spec = spec_from_args(args)
        relay = NetemRelay(listen, to, spec, seed=args.seed, speedup=args.speedup)
    except (ValueError, OSError) as exc:
        print(f"formation netem: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    stopped_by: list[int] = []

    def _on_signal(signum: int, frame: object) -> None:
        stopped_by.append(signum)
        stop.set()

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    print(f"formation netem: {args.listen} <-> {args.to}: {spec.describe()} (speedup {args.speedup:g}, "
          f"seed {args.seed}); Ctrl-C to stop", flush=True)
    try:
        relay.run(stop)
    finally:
        relay.close()
        for s, h in old.items():
            signal.signal(s, h)
    c = relay.counters()
    for d in ("forward", "reverse"):
        k = c[d]
        print(f"formation netem: {d}: {k['packets']} in, {k['dropped']} dropped ({k['dropped_outage']} in outages), "
              f"{k['duplicated']} duplicated, {k['reordered']} reordered, {k['delayed']} delayed, "
              f"{k['delivered']} delivered", flush=True)
    if args.counters_file:
        with open(args.counters_file, "a", encoding="utf-8") as fh:
            fh.write(json.dumps({"t_s": round(relay.t_s, 3), "spec": spec.describe(), **c}) + "\n")
    return EXIT_STOPPED if stopped_by else 0
