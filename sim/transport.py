"""Each vehicle's MAVLink port, in one of the layouts of :mod:`mavio.ports` (``formation sim --ports``).

A port owns its sockets, registers them with the server's selector (``data`` = the vehicle index),
turns readable sockets into ``(bytes, reply address or None)`` pieces for the server's receive path,
and sends the vehicle's datagrams (whole MAVLink frames, at most ``MAX_DATAGRAM`` bytes each) to
whoever that layout sends to. Every socket binds 127.0.0.1 unless the server is given another host.

- :class:`UdpListenPort` (``base``): binds BASE_PORT + i and answers whoever sent to it last, and any
  other address that sent within ``PEER_TIMEOUT_WALL_S`` (at most ``MAX_PEERS``), so two ground
  stations on one vehicle do not steal each other's link.
- :class:`Px4UdpPort` (``px4``): what PX4's ``Mavlink`` UDP link does. It binds 14580 + i and sends to
  127.0.0.1:14540 + i from boot, before anyone talks to it (``Mavlink::init_udp`` sets the default
  partner to 127.0.0.1:remote port; on POSIX ``send_finish`` sends there unconditionally). The first
  datagram from anyone becomes the partner at once, because the default partner is localhost
  (``MavlinkReceiver::run``: "set the address either if localhost or if 3 seconds have passed"), and
  PX4 never learns again (``set_client_source_initialized`` is never reset): from then on it answers
  only that ip:port. A second client's input is still parsed; it gets no replies.
- :class:`TcpServerPort` (``ardupilot``): ArduPilot SITL's SERIAL0 (``tcp:0``), a TCP server on
  5760 + 10 i serving one client at a time (``AP_HAL_SITL/UARTDriver.cpp``: it accepts while not
  connected, and listens again when the client leaves), so a client that reconnects is served again.
  The byte stream is cut into whole MAVLink frames before parsing (:class:`FrameSplitter`). Unlike
  SITL's ``tcp:0:wait`` the simulator does not stop its clock until the first client connects
  (in ``--lockstep`` its time starts with the first bytes a client sends).
"""

from __future__ import annotations

import selectors
import socket
import time
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavio.framing import MARKER_V2, frame_crc, frame_length_v2

Address = tuple[str, int]
Received = list[tuple[bytes, Address | None]]

PEER_TIMEOUT_WALL_S = 10.0
MAX_PEERS = 4
MARKER_V1 = 0xFE
HEADER_LEN_V1 = 6
TCP_BACKLOG_BYTES = 1 << 20  # unsent bytes kept for a slow TCP client; beyond it whole datagrams are dropped


def _crc_ok(buf: bytearray, k: int, known_only: bool = False) -> bool:
    """The CRC of the frame at ``buf[k]`` (complete) against its message's CRC_EXTRA; a message id the
    dialect does not know passes (it cannot be checked), unless ``known_only``."""
    if buf[k] == MARKER_V2:
        plen, head = buf[k + 1], 10
        msgid = buf[k + 7] | buf[k + 8] << 8 | buf[k + 9] << 16
    else:
        plen, head = buf[k + 1], HEADER_LEN_V1
        msgid = buf[k + 5]
    cls = mavlink2.mavlink_map.get(msgid)
    if cls is None:
        return not known_only
    end = k + head + plen
    return frame_crc(bytes(buf[k + 1:end]), cls.crc_extra) == (buf[end] | buf[end + 1] << 8)


class PortError(OSError):
    """A port cannot be opened (the server turns it into a SimError naming the vehicle)."""


class FrameSplitter:
    """Cuts a MAVLink byte stream into whole frames (v1 and v2, signed or not).

    :meth:`feed` returns every complete frame received so far, concatenated, and keeps an unfinished
    one for the next call. Bytes before a frame marker are passed on as they are (the parser counts
    them as ``bad_prefix``), so a corrupt stream loses at most the frames its garbage overlaps. A
    marker is a frame start only if its frame's CRC checks out (an unknown message id cannot be checked
    and is trusted); an unfinished one is given up once a whole valid frame follows it, so a stray
    0xFD / 0xFE byte cannot hold back the frames behind it. A stray marker byte is dropped (counted in
    ``stray_markers``): passed on, it would make the parser swallow the frames after it as its payload."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stray_markers = 0

    def feed(self, data: bytes) -> bytes:
        buf = self._buf
        buf += data
        k, n = 0, len(buf)
        while k < n:
            b = buf[k]
            if b == MARKER_V2:
                if k + 3 > n:
                    break
                length = frame_length_v2(buf[k + 1], buf[k + 2])
            elif b == MARKER_V1:
                if k + 2 > n:
                    break
                length = HEADER_LEN_V1 + buf[k + 1] + 2
            else:
                k += 1  # garbage: handed on, counted by the parser
                continue
            if k + length > n:
                if not self._valid_frame_after(buf, k + 1, n):
                    break
            elif _crc_ok(buf, k):
                k += length
                continue
            # a stray marker (a whole valid frame follows before its claimed end, or its CRC fails)
            del buf[k]
            n -= 1
            self.stray_markers += 1
        out = bytes(buf[:k])
        del buf[:k]
        return out

    @staticmethod
    def _valid_frame_after(buf: bytearray, start: int, n: int) -> bool:
        """Whether a whole frame with a good CRC starts somewhere in ``buf[start:n]``."""
        for j in range(start, n):
            b = buf[j]
            if b == MARKER_V2 and j + 3 <= n:
                length = frame_length_v2(buf[j + 1], buf[j + 2])
            elif b == MARKER_V1 and j + 2 <= n:
                length = HEADER_LEN_V1 + buf[j + 1] + 2
            else:
                continue
            if j + length <= n and _crc_ok(buf, j, known_only=True):
                return True
        return False

    @property
    def pending(self) -> int:
        return len(self._buf)


class VehiclePort:
    """One vehicle's MAVLink port (see the module docstring); subclasses implement a layout."""

    KIND: ClassVar[str] = ""

    def __init__(self, index: int, host: str, port: int) -> None:
        self.index = index
        self.host = host
        self.port = port
        self.tx_datagrams = 0
        self.tx_bytes = 0
        self.tx_errors = 0
        self.rx_errors = 0

    def describe(self) -> str:
        """What the start-up table prints for this vehicle."""
        raise NotImplementedError

    def open(self, sel: selectors.BaseSelector) -> None:
        raise NotImplementedError

    def readable(self, sock: socket.socket, sel: selectors.BaseSelector) -> Received:
        raise NotImplementedError

    def note_peer(self, addr: Address) -> None:
        """A datagram from ``addr`` reached the vehicle (after the link's impairments): a reply address."""

    def destinations(self) -> list[Address]:
        """Where the vehicle's datagrams go on UDP (besides ``--out``); empty for TCP."""
        return []

    def flush(self) -> None:
        """Write what is still queued (TCP); nothing to do on UDP."""

    def send(self, datagrams: list[bytes], outs: list[Address]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def _udp_socket(self, sel: selectors.BaseSelector) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.host, self.port))
        except OSError as exc:
            s.close()
            raise PortError(f"cannot bind UDP {self.host}:{self.port}: {exc.strerror or exc}") from None
        s.setblocking(False)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sel.register(s, selectors.EVENT_READ, self.index)
        return s

    def _sendto(self, sock: socket.socket, datagrams: list[bytes], dests: list[Address]) -> None:
        for d in dests:
            for dg in datagrams:
                try:
                    sock.sendto(dg, d)
                except OSError:
                    self.tx_errors += 1
                    continue
                self.tx_datagrams += 1
                self.tx_bytes += len(dg)

    @staticmethod
    def _read_udp(sock: socket.socket, into: Received) -> int:
        """Up to 256 datagrams; returns the number of read errors (an ICMP port unreachable from a
        vanished peer, for one)."""
        for _ in range(256):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return 0
            except OSError:
                return 1
            into.append((data, addr))
        return 0


class _UdpPort(VehiclePort):
    """One bound UDP socket; a layout says where replies go (:meth:`destinations`, :meth:`note_peer`)."""

    def __init__(self, index: int, host: str, port: int) -> None:
        super().__init__(index, host, port)
        self.sock: socket.socket | None = None

    def open(self, sel: selectors.BaseSelector) -> None:
        self.sock = self._udp_socket(sel)

    def readable(self, sock: socket.socket, sel: selectors.BaseSelector) -> Received:
        got: Received = []
        self.rx_errors += self._read_udp(sock, got)
        return got

    def send(self, datagrams: list[bytes], outs: list[Address]) -> None:
        if self.sock is None:
            return
        dests = list(outs)
        dests.extend(a for a in self.destinations() if a not in dests)
        self._sendto(self.sock, datagrams, dests)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class UdpListenPort(_UdpPort):
    """``base``: bind BASE_PORT + i, answer whoever talks to it (module docstring)."""

    KIND = "base"

    def __init__(self, index: int, host: str, port: int) -> None:
        super().__init__(index, host, port)
        self.peers: dict[Address, float] = {}  # address -> last wall time, most recent last

    def describe(self) -> str:
        return str(self.port)

    def note_peer(self, addr: Address) -> None:
        peers = self.peers
        peers.pop(addr, None)
        peers[addr] = time.monotonic()
        if len(peers) > MAX_PEERS:
            peers.pop(next(iter(peers)))

    def destinations(self) -> list[Address]:
        peers = self.peers
        if not peers:
            return []
        now = time.monotonic()
        last = next(reversed(peers))
        for addr in [a for a, t in peers.items() if now - t > PEER_TIMEOUT_WALL_S and a != last]:
            del peers[addr]
        return list(reversed(peers))


class Px4UdpPort(_UdpPort):
    """``px4``: bind 14580 + i, push to 127.0.0.1:14540 + i, lock onto the first sender (module docstring)."""

    KIND = "px4"

    def __init__(self, index: int, host: str, port: int, remote_port: int) -> None:
        super().__init__(index, host, port)
        self.partner: Address = ("127.0.0.1", remote_port)
        self.partner_learned = False

    def describe(self) -> str:
        return f"{self.port}->{self.partner[1]}"

    def note_peer(self, addr: Address) -> None:
        if not self.partner_learned:  # the first sender, once and for good
            self.partner = (addr[0], int(addr[1]))
            self.partner_learned = True

    def destinations(self) -> list[Address]:
        return [self.partner]


class TcpServerPort(VehiclePort):
    """``ardupilot``: a TCP server on 5760 + 10 i, one client at a time (module docstring)."""

    KIND = "ardupilot"

    def __init__(self, index: int, host: str, port: int) -> None:
        super().__init__(index, host, port)
        self.listener: socket.socket | None = None
        self.client: socket.socket | None = None
        self.client_addr: Address | None = None
        self.udp_out: socket.socket | None = None  # for --out only
        self.splitter = FrameSplitter()
        self._pending = bytearray()
        self.connections = 0

    def describe(self) -> str:
        return f"tcp:{self.port}"

    def open(self, sel: selectors.BaseSelector) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a restarted simulator rebinds at once
        try:
            s.bind((self.host, self.port))
            s.listen(1)
        except OSError as exc:
            s.close()
            raise PortError(f"cannot listen on TCP {self.host}:{self.port}: {exc.strerror or exc}") from None
        s.setblocking(False)
        self.listener = s
        sel.register(s, selectors.EVENT_READ, self.index)

    def readable(self, sock: socket.socket, sel: selectors.BaseSelector) -> Received:
        if sock is self.listener:
            self._accept(sel)
            return []
        if sock is not self.client:
            return []
        chunks: list[bytes] = []
        closed = False
        for _ in range(64):
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.rx_errors += 1
                closed = True
                break
            if not data:
                closed = True
                break
            chunks.append(data)
        frames = self.splitter.feed(b"".join(chunks)) if chunks else b""
        if closed:
            self._drop_client(sel)
        return [(frames, None)] if frames else []

    def _accept(self, sel: selectors.BaseSelector) -> None:
        assert self.listener is not None
        try:
            conn, addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.rx_errors += 1
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client, self.client_addr = conn, (addr[0], int(addr[1]))
        self.connections += 1
        self.splitter = FrameSplitter()
        self._pending = bytearray()
        # one client at a time: the next one waits in the backlog until this one leaves
        sel.unregister(self.listener)
        sel.register(conn, selectors.EVENT_READ, self.index)

    def _drop_client(self, sel: selectors.BaseSelector) -> None:
        if self.client is None:
            return
        try:
            sel.unregister(self.client)
        except (KeyError, ValueError):
            pass
        self.client.close()
        self.client, self.client_addr = None, None
        self._pending = bytearray()
        if self.listener is not None:
            sel.register(self.listener, selectors.EVENT_READ, self.index)

    def send(self, datagrams: list[bytes], outs: list[Address]) -> None:
        if outs:
            if self.udp_out is None:
                self.udp_out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.udp_out.setblocking(False)
            self._sendto(self.udp_out, datagrams, outs)
        if self.client is None:
            return
        for dg in datagrams:
            if len(self._pending) + len(dg) > TCP_BACKLOG_BYTES:
                self.tx_errors += 1  # a stalled client: drop whole frames, never a part of one
                continue
            self._pending += dg
            self.tx_datagrams += 1
            self.tx_bytes += len(dg)
        self.flush()

    def flush(self) -> None:
        """Write what the client's socket takes now (never blocks)."""
        if self.client is None or not self._pending:
            return
        try:
            sent = self.client.send(self._pending)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.tx_errors += 1
            self._pending = bytearray()  # the client is gone; the next read sees it closed
            return
        del self._pending[:sent]

    def close(self) -> None:
        for s in (self.client, self.listener, self.udp_out):
            if s is not None:
                s.close()
        self.client = self.listener = self.udp_out = None
