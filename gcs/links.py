"""MAVLink links: pymavlink-style URLs (parsed by :func:`mavio.urls.parse_url`) -> non-blocking asyncio
transports. Signing: :mod:`mavio.signing`; key files: :mod:`mavio.keys`.

Every link kind of :mod:`mavio.urls` (any pymavlink or MAVSDK spelling of it):

- ``udpin``    bind and listen; a message for a system goes to the address that system talks from,
  a broadcast to every address heard (pymavlink's udpin answers every client too).
- ``udpout``   send to a fixed address (the vehicle answers whoever contacts it).
- ``udpbcast`` send to a (broadcast) address with SO_BROADCAST until the first packet arrives, then
  only to its sender (pymavlink's udpbcast locks on the same way).
- ``tcp``      connect as a client (ArduPilot SITL serves TCP 5760 + 10 N); a dropped connection is
  re-established by itself (sends in between are dropped and counted).
- ``tcpin``    listen for one TCP client at a time (pymavlink's backlog of 1): a second client while
  one is connected is refused (closed, logged); after a disconnect the next client is taken.
  Sends while no client is connected are dropped and counted.
- ``serial``   a tty, raw 8N1 at the URL's baud rate; RTS/CTS with ``serial_flowcontrol://``.

Each link owns its own pymavlink ``MAVLink`` codec object (MAVLink 2, its own sequence numbers and
parser state): nothing depends on pymavlink's module-global dialect selection. Receiving is driven
by the event loop's reader for the link's file descriptor (one per link, never blocking); every
decoded message is handed to ``on_message(link, msg)``. A handler's exception is logged and counted,
and the link keeps running.
"""

from __future__ import annotations

import asyncio
import logging
import os
import select
import socket
import termios
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs import telemetry
from gcs.codec import FAST, decode_datagram, encode, pack_payload, to_message
from mavio.errors import LinkError
from mavio.signing import GROUND_STATION_POLICY, SignedMAVLink
from mavio.urls import SERIAL_BAUDS, LinkAddress, parse_url

log = logging.getLogger("gcs.links")

MAV_COMP_ID_MISSIONPLANNER = 190
UDP_RCVBUF_BYTES = 8 * 1024 * 1024  # absorbs bursts from many vehicles while the loop is busy

MessageHandler = Callable[["Link", Any], None]


def new_codec(src_system: int, src_component: int = MAV_COMP_ID_MISSIONPLANNER, key: bytes | None = None,
              link_id: int = 0) -> Any:
    """A fresh MAVLink 2 codec (own sequence numbers and parser state).

    With ``key``: every outgoing message is signed (``link_id`` tells this link's stream apart, the
    timestamp starts at the wall clock and only grows) and only correctly signed input is accepted
    (:func:`mavio.signing.check_signature`, :data:`mavio.signing.GROUND_STATION_POLICY`: nothing
    unsigned); anything else (unsigned, wrongly signed, replayed) becomes BAD_DATA and is counted by
    reason in ``mav.reject_reasons``, never dispatched."""
    mav = SignedMAVLink(None, srcSystem=src_system, srcComponent=src_component, policy=GROUND_STATION_POLICY)
    mav.robust_parsing = True  # garbage bytes become BAD_DATA instead of exceptions
    if key is not None:
        mav.enable_signing(key, link_id)
    return mav


class Link:
    """One MAVLink transport with its own codec. Use :func:`open_link` to create one."""

    def __init__(self, url: str, address: LinkAddress, src_system: int,
                 on_message: MessageHandler | None = None, tlog: Any | None = None,
                 key: bytes | None = None, link_id: int = 0) -> None:
        self.url = url
        self.address = address
        self.mav = new_codec(src_system, key=key, link_id=link_id)
        self.on_message = on_message
        # optional: the hot telemetry (message ids in field_ids) as value tuples instead of objects,
        # on_fields(link, msgid, src_system, src_component, seq, values) -> taken (False: on_message)
        self.on_fields: Callable[[Link, int, int, int, int, tuple], bool] | None = None
        self.field_ids: frozenset[int] = frozenset()
        self._tlog = tlog
        self._fast_lane = False
        self._rx_messages = 0  # decoded here; the receive kernel's count is added (rx_messages)
        self._rx_bytes = 0
        self.rx_bad = 0
        self.tx_messages = 0
        self.tx_dropped = 0  # no peer yet (udpin before the first packet) or write failure
        self.handler_errors = 0
        self.rx_unverifiable = 0  # unknown message ids while signing is on (their signature is never checked)
        self.closed = False
        self._datagrams = address.kind in ("udpin", "udpout", "udpbcast")
        self._transport: Any = None
        self._server: asyncio.AbstractServer | None = None  # tcpin
        self._peer: tuple[str, int] | None = None
        self._peer_of: dict[int, tuple[str, int]] = {}  # udpin: where each system id talks from
        self._fd: int | None = None
        self._out_buf = bytearray()
        self.reconnects = 0
        self._reconnect_task: asyncio.Task | None = None

    def __repr__(self) -> str:
        return f"Link({self.url})"

    # -- the compiled fast lane (gcs.telemetry) --------------------------------------------------
    def _lane(self) -> tuple[telemetry.FastLane, int] | None:
        t = self._transport
        if isinstance(t, _UdpSocket) and t._hub is not None and not t.closed:
            return t._hub.lane, t.fd
        return None

    def fleet_table(self) -> telemetry.FleetTable | None:
        """The table the receive kernel of this link's socket fills (None: no kernel reads this link)."""
        lane = self._lane()
        return lane[0].table if lane is not None else None

    @property
    def fast_lane(self) -> bool:
        """Whether the receive kernel may apply this link's hot telemetry itself (only to the vehicles
        routed with :meth:`route_vehicle`; never on a signed link, whose signatures pymavlink checks)."""
        return self._fast_lane

    @fast_lane.setter
    def fast_lane(self, on: bool) -> None:
        self._fast_lane = bool(on) and self.mav.signing.secret_key is None
        lane = self._lane()
        if lane is not None:
            lane[0].set_flag(lane[1], telemetry.FD_FAST, self._fast_lane)

    def route_vehicle(self, sysid: int, row: int | None) -> None:
        """Let the kernel apply ``sysid``'s hot telemetry on this link to ``row`` of :meth:`fleet_table`
        (None: no longer)."""
        lane = self._lane()
        if lane is not None:
            lane[0].slot_of[lane[1], sysid & 0xFF] = -1 if row is None else row

    @property
    def tlog(self) -> Any:
        return self._tlog

    @tlog.setter
    def tlog(self, value: Any) -> None:
        self._tlog = value
        lane = self._lane()
        if lane is not None:
            lane[0].set_flag(lane[1], telemetry.FD_TLOG, value is not None)

    @property
    def rx_messages(self) -> int:
        lane = self._lane()
        return self._rx_messages + (int(lane[0].rx[lane[1], 0]) if lane is not None else 0)

    @property
    def rx_bytes(self) -> int:
        lane = self._lane()
        return self._rx_bytes + (int(lane[0].rx[lane[1], 1]) if lane is not None else 0)

    def _single_peer(self) -> tuple[str, int] | None:
        """The one address every system on this link talks from (None: none yet, or several)."""
        if self.address.kind == "udpout":  # a connected socket hears only its peer
            return self.address.host, self.address.port
        if self.address.kind == "udpbcast":  # connected to its peer once locked on
            return self._peer
        peer = self._peer
        if peer is None or any(a != peer for a in self._peer_of.values()):
            return None
        return peer

    # -- receive ------------------------------------------------------------------------------
    def feed(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        """Decode received bytes and dispatch every complete message (``addr``: UDP source).

        A UDP datagram holds whole frames: unsigned links decode it with :func:`gcs.codec.decode_datagram`
        (the same pymavlink objects at a third of the cost, and the ids in ``field_ids`` as value tuples
        for ``on_fields``; a frame cut off at its end is dropped as BAD_DATA, never glued to the next
        datagram). Byte streams (TCP, serial) and signed links go through pymavlink's parser."""
        self._rx_bytes += len(data)
        try:
            if self._datagrams and self.mav.signing.secret_key is None:
                msgs = decode_datagram(self.mav, data, self.field_ids if self.on_fields is not None else frozenset())
            else:
                msgs = self.mav.parse_buffer(data)
        except Exception as exc:  # parser state is reset by pymavlink; keep going
            self.rx_bad += 1
            log.warning("%s: cannot parse %d bytes: %s", self.url, len(data), exc)
            return
        if not msgs:
            return
        signed = self.mav.signing.secret_key is not None
        on_message = self.on_message
        for msg in msgs:
            if type(msg) is tuple:  # hot telemetry as values (decode_datagram)
                if self._take_fields(msg, addr):
                    continue
                msg = to_message(msg)  # the handler wants the object after all
            if msg.get_type() == "BAD_DATA":
                self.rx_bad += 1
                continue
            if signed and isinstance(msg, mavlink2.MAVLink_unknown):
                # pymavlink returns unknown message ids before it checks the signature: unverifiable
                self.rx_unverifiable += 1
                continue
            self._rx_messages += 1
            if addr is not None:
                self._peer_of[msg.get_srcSystem()] = addr
            if self.tlog is not None:
                self.tlog.write(msg.get_msgbuf())
            if on_message is not None:
                try:
                    on_message(self, msg)
                except Exception:
                    self.handler_errors += 1
                    log.exception("%s: handler failed on %s", self.url, msg.get_type())

    def _take_fields(self, item: tuple, addr: tuple[str, int] | None) -> bool:
        """Offer a value tuple to ``on_fields``; False: it wants the message object."""
        msgid, src, comp, seq, values, frame = item
        if self.on_fields is None:
            return False
        try:
            if not self.on_fields(self, msgid, src, comp, seq, values):
                return False
        except Exception:
            self.handler_errors += 1
            log.exception("%s: handler failed on message id %d", self.url, msgid)
        self._rx_messages += 1
        if addr is not None:
            self._peer_of[src] = addr
        if self.tlog is not None:
            self.tlog.write(frame)
        return True

    # -- send ---------------------------------------------------------------------------------
    def send(self, msg: Any) -> bytes:
        """Pack ``msg`` with this link's codec (sequence, system id) and send it."""
        buf = encode(self.mav, msg) or bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256  # pack() does not advance it (MAVLink.send() would)
        self.mav.total_packets_sent += 1
        self.send_raw(buf, getattr(msg, "target_system", getattr(msg, "target", 0)))
        return buf

    def send_payload(self, msgid: int, payload: bytes, target: int = 0) -> bytes:
        """Send a message given as its payload in wire order (the hot setpoints: no object built)."""
        buf = pack_payload(self.mav, msgid, payload)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.mav.total_packets_sent += 1
        self.send_raw(buf, target)
        return buf

    def _fast_destination(self, target: int) -> tuple[int, int, int] | None:
        """(fd, ipv4, port; 0 for a connected socket) that :func:`send_payloads` may send a frame for
        ``target`` to in its compiled loop, or None: this link sends it itself (:meth:`send_payload`)."""
        lane = self._lane()
        if lane is None or self.closed or self.mav.signing.sign_outgoing:
            return None
        if self.address.kind == "udpout" or (self.address.kind == "udpbcast" and self._peer is not None):
            return lane[1], 0, 0
        if self.address.kind == "udpbcast":
            return None  # not locked on yet: the broadcast goes out from Python
        addr = self._peer_of.get(target) if target else None
        if addr is None:
            if self._peer is None or not (target or len(self._peer_of) <= 1):
                return None  # no peer yet (dropped and counted there), or a broadcast to several
            addr = self._peer
        ip = _ipv4_cached(addr[0])
        return None if ip is None else (lane[1], ip, addr[1])

    def send_raw(self, buf: bytes, target: int | None = None) -> None:
        """Send already-packed bytes (used to relay other systems' messages unchanged).

        On a ``udpin`` link that several systems talk to (a router, a simulator sending every
        vehicle to one port), a message for ``target`` goes to the address that system talks
        from; broadcasts (0 / no target) go to every known address.
        """
        if self.closed:
            self.tx_dropped += 1
            return
        if not self._write(buf, target):
            self.tx_dropped += 1
            return
        self.tx_messages += 1
        if self.tlog is not None:
            self.tlog.write(buf)

    def _write(self, buf: bytes, target: int | None = None) -> bool:
        kind = self.address.kind
        try:
            if kind == "udpout":
                self._transport.sendto(buf)
            elif kind == "udpbcast":
                # locked on: the socket is connected to the peer; before that, the broadcast address
                self._transport.sendto(buf, None if self._peer is not None else self.address.endpoint)
            elif kind == "udpin":
                if self._peer is None:
                    return False
                addr = self._peer_of.get(target) if target else None
                if addr is not None:
                    self._transport.sendto(buf, addr)
                elif target or len(self._peer_of) <= 1:
                    self._transport.sendto(buf, self._peer)
                else:
                    for a in set(self._peer_of.values()):
                        self._transport.sendto(buf, a)
            elif kind in ("tcp", "tcpin"):
                if self._transport is None:
                    return False
                self._transport.write(buf)
            else:
                return self._serial_write(buf)
        except OSError as exc:
            log.debug("%s: send failed: %s", self.url, exc)
            return False
        return True

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._peer

    # -- serial -------------------------------------------------------------------------------
    def _serial_write(self, buf: bytes) -> bool:
        assert self._fd is not None
        loop = asyncio.get_running_loop()
        if self._out_buf:
            self._out_buf += buf
            return True
        try:
            n = os.write(self._fd, buf)
        except BlockingIOError:
            n = 0
        if n < len(buf):
            self._out_buf += buf[n:]
            loop.add_writer(self._fd, self._serial_flush)
        return True

    def _serial_flush(self) -> None:
        assert self._fd is not None
        try:
            n = os.write(self._fd, self._out_buf)
        except BlockingIOError:
            return
        except OSError as exc:
            log.warning("%s: write failed: %s", self.url, exc)
            n = len(self._out_buf)
        del self._out_buf[:n]
        if not self._out_buf:
            asyncio.get_running_loop().remove_writer(self._fd)

    def _serial_read(self) -> None:
        assert self._fd is not None
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return
        except OSError as exc:
            log.error("%s: read failed, closing: %s", self.url, exc)
            self.close()
            return
        if data:
            self.feed(data)

    # -- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._reconnect_task is not None:
            self._reconnect_task.cancel()
        if self._transport is not None:
            self._transport.close()
        if self._server is not None:
            self._server.close()
        if self._fd is not None:
            loop = asyncio.get_running_loop()
            loop.remove_reader(self._fd)
            loop.remove_writer(self._fd)
            os.close(self._fd)
            self._fd = None

    def stats(self) -> dict[str, int]:
        sg = self.mav.signing
        rr = getattr(self.mav, "reject_reasons", {})
        return {"rx_messages": self.rx_messages, "rx_bad": self.rx_bad, "rx_bytes": self.rx_bytes,
                "rx_bad_signature": sg.badsig_count, "rx_unsigned_rejected": sg.reject_count,
                "rx_signing_unsigned": rr.get("unsigned", 0), "rx_signing_bad_signature": rr.get("bad_signature", 0),
                "rx_signing_replay": rr.get("replay", 0), "rx_signing_unverifiable": self.rx_unverifiable,
                "tx_messages": self.tx_messages, "tx_dropped": self.tx_dropped,
                "handler_errors": self.handler_errors}


_IPV4: dict[str, int | None] = {}


def _ipv4_cached(host: str) -> int | None:
    ip = _IPV4.get(host, -1)
    if ip == -1:
        ip = _IPV4[host] = telemetry.ipv4(host)
    return ip


def send_payloads(links: Sequence[Link], msgid: int, payloads: Sequence[bytes], targets: Sequence[int]) -> None:
    """``links[k].send_payload(msgid, payloads[k], targets[k])`` for every k: :func:`send_payload_rows`."""
    size = FAST[msgid].size
    rows = np.frombuffer(bytearray(b"".join(payloads)), dtype=np.uint8).reshape(len(payloads), size)
    send_payload_rows(links, msgid, rows, targets)


def send_payload_rows(links: Sequence[Link], msgid: int, payloads: np.ndarray, targets: Sequence[int]) -> None:
    """``links[k].send_payload(msgid, payloads[k], targets[k])`` for every k, the payloads (one message type,
    wire order) as the rows of a byte array, and one compiled loop of ``sendto`` calls for the unsigned UDP
    links. At 200 vehicles a control tick's setpoints cost 2 ms sent one by one from Python, most of it
    not in the system calls."""
    spec = FAST[msgid]
    payloads = np.ascontiguousarray(payloads, dtype=np.uint8)
    if payloads.shape != (len(links), spec.size):
        raise ValueError(f"{spec.name}: {len(links)} payloads of {spec.size} bytes expected, got {payloads.shape}")
    rows: list[int] = []
    dest: list[tuple[int, int, int]] = []
    seqs: list[int] = []
    for k, link in enumerate(links):
        d = link._fast_destination(targets[k]) if isinstance(link, Link) else None
        if d is None:
            link.send_payload(msgid, payloads[k].tobytes(), targets[k])
            continue
        mav = link.mav
        rows.append(k)
        dest.append(d)
        seqs.append(mav.seq)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
    if not rows:
        return
    m = len(rows)
    body = payloads if m == len(links) else payloads[rows]
    dst = np.array(dest, dtype=np.int64).reshape(m, 3).T.copy()  # contiguous rows: the types the kernel was built for
    ids = np.array([(links[k].mav.srcSystem, links[k].mav.srcComponent) for k in rows], dtype=np.int64).T.copy()
    frames = np.zeros((m, spec.size + 12), dtype=np.uint8)
    lengths = np.zeros(m, dtype=np.int64)
    results = np.zeros(m, dtype=np.int64)
    telemetry.send_frames(dst[0], dst[1], dst[2], np.array(seqs, dtype=np.int64), ids[0], ids[1], msgid,
                          spec.extra[0], body, frames, lengths, results)
    for j, k in enumerate(rows):
        link = links[k]
        if results[j] < 0:
            link.tx_dropped += 1
            continue
        link.tx_messages += 1
        if link.tlog is not None:
            link.tlog.write(frames[j, :lengths[j]].tobytes())


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, link: Link) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        link = self.link
        kind = link.address.kind
        if kind == "udpin":
            link._peer = addr
            link.feed(data, addr)
        elif kind == "udpbcast":
            if link._peer is None:  # lock on to the first sender, as pymavlink's udpbcast does
                link._peer = addr
                try:
                    link._transport.sock.connect(addr)  # from now on the kernel drops everyone else
                except OSError as exc:
                    log.warning("%s: cannot lock on to %s:%d: %s", link.url, addr[0], addr[1], exc)
                log.info("%s: locked on to %s:%d", link.url, addr[0], addr[1])
            elif addr != link._peer:
                return
            link.feed(data, addr)
        else:
            link.feed(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable on udpout before the vehicle is up: expected, not fatal
        log.debug("%s: %s", self.link.url, exc)


class _UdpHub:
    """Every UDP link of one event loop behind a single epoll descriptor (Linux).

    The event loop wakes up once for all the sockets that have data, and the receive kernel
    (:func:`gcs.telemetry.ingest`) reads one datagram from every ready socket per round (vehicles
    are served in turn) until none has data: after a pause of the ground station every vehicle's
    backlog is taken in before the next control tick runs. The kernel applies the hot telemetry of
    routed vehicles to the fleet table itself; every other datagram it hands back, in arrival order,
    to its link's ``feed``. ``listeners`` run after each batch (see :func:`after_receive`)."""

    ROUNDS_MAX = 4096  # a flood cannot keep the loop from its timers for longer than this many rounds
    _hubs: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, _UdpHub] = weakref.WeakKeyDictionary()

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop_ref = weakref.ref(loop)  # the hub lives as long as its loop, never longer
        self._epoll = select.epoll()
        self._by_fd: dict[int, _UdpSocket] = {}
        self.lane = telemetry.FastLane()
        self.listeners: list[Callable[[], None]] = []
        loop.add_reader(self._epoll.fileno(), self._ready)

    @classmethod
    def of(cls, loop: asyncio.AbstractEventLoop) -> _UdpHub:
        hub = cls._hubs.get(loop)
        if hub is None:
            hub = cls._hubs[loop] = cls(loop)
        return hub

    def add(self, us: _UdpSocket) -> None:
        fd = us.fd
        self._by_fd[fd] = us
        self.lane.add(fd)
        link = us.link
        self.lane.set_flag(fd, telemetry.FD_FAST, link.fast_lane)
        self.lane.set_flag(fd, telemetry.FD_TLOG, link.tlog is not None)
        self._epoll.register(fd, select.EPOLLIN)

    def remove(self, us: _UdpSocket) -> None:
        fd = us.fd
        if self._by_fd.pop(fd, None) is not None:
            self._epoll.unregister(fd)
            messages, nbytes = self.lane.remove(fd)  # the number may be reused: keep the counts on the link
            us.link._rx_messages += messages
            us.link._rx_bytes += nbytes
        if not self._by_fd:
            loop = self._loop_ref()
            if loop is not None:
                self._hubs.pop(loop, None)
                if not loop.is_closed():
                    loop.remove_reader(self._epoll.fileno())
            self._epoll.close()

    def _ready(self) -> None:
        lane, by_fd, epfd = self.lane, self._by_fd, self._epoll.fileno()
        rounds_left = self.ROUNDS_MAX
        while rounds_left > 0:
            n_slow, n_tlog, rounds, done = lane.run(epfd, rounds_left)
            rounds_left -= max(rounds, 1)
            for k in range(n_tlog):  # first: each socket's fast datagrams came before its slow ones
                fd, frame = lane.tlog_frame(k)
                us = by_fd.get(fd)
                if us is not None and us.link.tlog is not None:
                    us.link.tlog.write(frame)
            for k in range(n_slow):
                fd, data, addr = lane.slow_datagram(k)
                us = by_fd.get(fd)
                if us is not None:
                    us._proto.datagram_received(data, addr)
                    if fd in by_fd:  # the handler may have closed it
                        lane.set_peer(fd, us.link._single_peer())
            if done:
                break
        for listener in list(self.listeners):
            try:
                listener()
            except Exception:
                log.exception("receive listener failed")


def after_receive(callback: Callable[[], None]) -> Callable[[], None]:
    """Call ``callback()`` after every batch of datagrams the running loop's UDP links take in (once the
    hot telemetry is in the vehicles' state), until it is stopped (the function returned) or the loop's
    last UDP link closes. Linux (epoll) only."""
    if not hasattr(select, "epoll"):
        raise RuntimeError("after_receive needs epoll (Linux)")
    hub = _UdpHub.of(asyncio.get_running_loop())
    hub.listeners.append(callback)

    def stop() -> None:
        if callback in hub.listeners:
            hub.listeners.remove(callback)

    return stop


class _UdpSocket:
    """A non-blocking UDP socket, read by its loop's :class:`_UdpHub` (or, without epoll, by a reader
    of its own that drains every queued datagram, up to ``DRAIN_MAX``, per wake-up)."""

    DRAIN_MAX = 4096

    def __init__(self, sock: socket.socket, link: Link) -> None:
        self.sock = sock
        self.fd = sock.fileno()
        self.link = link
        self.closed = False
        self._proto = _Datagram(link)
        self._loop = asyncio.get_running_loop()
        self._hub: _UdpHub | None = None
        if hasattr(select, "epoll"):
            self._hub = _UdpHub.of(self._loop)
            self._hub.add(self)
        else:
            self._loop.add_reader(sock.fileno(), self._read_ready)

    def read_one(self) -> bool:
        """Read and dispatch one datagram; False when none was waiting."""
        try:
            data, addr = self.sock.recvfrom(65536)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError as exc:  # ICMP port unreachable before the vehicle is up: expected
            self._proto.error_received(exc)
            return False
        self._proto.datagram_received(data, addr)
        return True

    def _read_ready(self) -> None:
        for _ in range(self.DRAIN_MAX):
            if not self.read_one():
                return

    def sendto(self, buf: bytes, addr: tuple[str, int] | None = None) -> None:
        if addr is None:
            self.sock.send(buf)
        else:
            self.sock.sendto(buf, addr)

    def close(self) -> None:
        try:
            if self._hub is not None:
                self._hub.remove(self)
            else:
                self._loop.remove_reader(self.sock.fileno())
        except (ValueError, RuntimeError, OSError):
            pass
        self.closed = True
        self.sock.close()


class _Stream(asyncio.Protocol):
    def __init__(self, link: Link) -> None:
        self.link = link

    def data_received(self, data: bytes) -> None:
        self.link.feed(data)

    def connection_lost(self, exc: Exception | None) -> None:
        link = self.link
        if link.closed or link._transport is not getattr(self, "transport", link._transport):
            return
        log.error("%s: connection lost (%s); reconnecting", link.url, exc or "closed by peer")
        link.reconnects += 1
        link._transport = None  # sends are dropped (and counted) until the connection is back
        link._reconnect_task = asyncio.get_running_loop().create_task(_reconnect(link))

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport


class _ServerStream(asyncio.Protocol):
    """One accepted connection of a ``tcpin`` link: the link's transport while it lasts."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        link = self.link
        peer = transport.get_extra_info("peername")
        if link.closed or link._transport is not None:
            log.warning("%s: refused a second TCP client %s (one at a time)", link.url, peer)
            transport.close()
            return
        self.transport = transport
        sock = transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        link._transport = transport
        link._peer = peer[:2] if peer else None
        log.info("%s: TCP client %s connected", link.url, peer)

    def data_received(self, data: bytes) -> None:
        if self.transport is not None and self.link._transport is self.transport:
            self.link.feed(data)

    def connection_lost(self, exc: Exception | None) -> None:
        link = self.link
        if self.transport is not None and link._transport is self.transport:
            log.warning("%s: TCP client disconnected (%s); waiting for the next one", link.url,
                        exc or "closed by peer")
            link._transport = None  # sends are dropped (and counted) until a client connects
            link._peer = None
            link.reconnects += 1


async def _tcp_connect(link: Link) -> None:
    loop = asyncio.get_running_loop()
    addr = link.address
    link._transport, _ = await loop.create_connection(lambda: _Stream(link), addr.host, addr.port)
    sock = link._transport.get_extra_info("socket")
    if sock is not None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


async def _reconnect(link: Link) -> None:
    """A TCP link (ArduPilot SITL, a telemetry radio bridge) comes back by itself: keep trying."""
    while not link.closed:
        try:
            await _tcp_connect(link)
            log.warning("%s: reconnected", link.url)
            return
        except OSError:
            await asyncio.sleep(0.5)


async def open_link(url: str | LinkAddress, src_system: int = 255, on_message: MessageHandler | None = None,
                    tlog: Any | None = None, connect_timeout_s: float = 10.0, key: bytes | None = None,
                    link_id: int = 0, *, udp: str = "udpin") -> Link:
    """Open a link; raises LinkError (naming the URL) when it cannot be opened.

    ``url``: a string (parsed with :func:`mavio.urls.parse_url`, ``udp`` saying what ``udp:`` and a
    bare ``HOST:PORT`` mean) or an already parsed address."""
    addr = url if isinstance(url, LinkAddress) else parse_url(url, udp=udp)
    url = str(addr)
    link = Link(url, addr, src_system, on_message, tlog, key, link_id)
    loop = asyncio.get_running_loop()
    try:
        if addr.kind in ("udpin", "udpout", "udpbcast"):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
            if addr.kind == "udpin":
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((addr.host, addr.port))
            elif addr.kind == "udpbcast":
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
            else:
                sock.connect((addr.host, addr.port))
            sock.setblocking(False)
            link._transport = _UdpSocket(sock, link)
        elif addr.kind == "tcpin":
            link._server = await loop.create_server(lambda: _ServerStream(link), addr.host, addr.port,
                                                    family=socket.AF_INET, backlog=1, reuse_address=True)
        elif addr.kind == "tcp":
            deadline = loop.time() + connect_timeout_s
            while True:
                try:
                    await _tcp_connect(link)
                    break
                except OSError as exc:
                    if loop.time() > deadline:
                        raise LinkError(f"{url}: cannot connect within {connect_timeout_s} s: {exc}") from exc
                    await asyncio.sleep(0.5)
        else:
            link._fd = _open_serial(addr.device, addr.baud, flow_control=addr.flow_control)
            loop.add_reader(link._fd, link._serial_read)
    except LinkError:
        raise
    except OSError as exc:
        raise LinkError(f"{url}: cannot open: {exc.strerror or exc}") from exc
    except termios.error as exc:  # not a tty (e.g. a plain file given as the serial device)
        raise LinkError(f"{url}: cannot open: {addr.device} is not a serial port ({exc.args[-1]})") from exc
    log.info("link %s open", url)
    return link


def _open_serial(device: str, baud: int, *, flow_control: bool = False) -> int:
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        attrs = termios.tcgetattr(fd)
        iflag, oflag, cflag, lflag, _, _, cc = attrs
        # raw 8N1: MAVLink is binary
        iflag &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR
                   | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF)
        oflag &= ~termios.OPOST
        lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
        cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB)
        cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
        cflag = cflag | termios.CRTSCTS if flow_control else cflag & ~termios.CRTSCTS
        cc[termios.VMIN] = 0
        cc[termios.VTIME] = 0
        speed = SERIAL_BAUDS[baud]
        termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])
    except Exception:
        os.close(fd)
        raise
    return fd
