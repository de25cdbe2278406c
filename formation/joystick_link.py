"""The UDP side of ``formation joystick``: one MAVLink 2 codec over our own socket.

One ``pymavlink`` MAVLink object per link (no process-global dialect state), sending to the
ground station's ``udpout:HOST:PORT`` address and reading its replies (``mission_t``) from the
same socket. Optional MAVLink 2 signing with a 32-byte key.

Built from :mod:`mavio` (URL, key file, signing clock, the codec with
:data:`mavio.signing.ACCEPT_UNSIGNED_POLICY`), not on :class:`gcs.links.Link`: that one is an asyncio
transport whose input is driven by an event loop, while the joystick polls a plain non-blocking
socket from its own fixed-rate loop (``fileno()`` + :meth:`JoystickLink.receive`) and needs none of the
ground station's fast lane, routing or reconnects.
"""

from __future__ import annotations

import ipaddress
import socket
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavio.errors import LinkError
from mavio.signing import ACCEPT_UNSIGNED_POLICY, SignedMAVLink, signing_timestamp
from mavio.urls import LinkAddress, parse_url

MAV_COMP_ID_MISSIONPLANNER = 190
MISSION_T_NAME = "mission_t"


TO_HINT = "the ground station listens with udpin"


def parse_to_url(url: str | LinkAddress) -> LinkAddress:
    """A UDP output in any spelling (``udpout:HOST:PORT``, ``udpout://HOST:PORT``, MAVProxy's ``HOST:PORT``):
    the ground station listens with udpin; :class:`mavio.errors.UrlError`."""
    if isinstance(url, LinkAddress):
        url = url.text or url.canonical
    return parse_url(url, ("udpout",), what="--to", hint=TO_HINT, udp="udpout")


class _SocketFile:
    """The ``file`` of a pymavlink codec: each write is one datagram to the destination."""

    def __init__(self, sock: socket.socket, addr: tuple[str, int]) -> None:
        self.sock = sock
        self.addr = addr

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.addr)


class JoystickLink:
    """MANUAL_CONTROL + HEARTBEAT out, NAMED_VALUE_FLOAT ``mission_t`` in."""

    def __init__(self, url: str | LinkAddress, sysid: int = 255, compid: int = MAV_COMP_ID_MISSIONPLANNER,
                 key: bytes | None = None, link_id: int = 0) -> None:
        dest = parse_to_url(url)
        try:
            infos = socket.getaddrinfo(dest.host, dest.port, socket.AF_INET, socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise LinkError(f"--to {str(url)!r}: cannot resolve {dest.host!r}: {exc.strerror}") from exc
        addr = infos[0][4][:2]
        self.addr: tuple[str, int] = (str(addr[0]), int(addr[1]))
        self.url = str(url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # stay on loopback when the ground station is local; otherwise any interface
        local = "127.0.0.1" if ipaddress.ip_address(self.addr[0]).is_loopback else "0.0.0.0"
        try:
            self.sock.bind((local, 0))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"--to {str(url)!r}: cannot open a UDP socket: {exc.strerror or exc}") from exc
        self.sock.setblocking(False)
        # replies (mission_t) may come unsigned; they only pace the script
        self.mav = SignedMAVLink(_SocketFile(self.sock, self.addr), srcSystem=sysid, srcComponent=compid,
                                 policy=ACCEPT_UNSIGNED_POLICY)
        self.signed = key is not None
        if key is not None:
            self.mav.enable_signing(key, link_id)
        self.sent_manual = 0
        self.sent_heartbeat = 0
        self.send_errors = 0
        self.last_send_error = ""

    def fileno(self) -> int:
        return self.sock.fileno()

    def _send(self, msg: Any) -> bool:
        if self.signed:
            # keep the signing clock near real time (it must only ever increase)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, signing_timestamp())
        try:
            self.mav.send(msg)
        except OSError as exc:
            # e.g. no route: keep trying on the next tick; the caller shows the error
            self.send_errors += 1
            self.last_send_error = exc.strerror or str(exc)
            return False
        return True

    def send_manual(self, target: int, x: int, y: int, z: int, r: int, buttons: int = 0) -> bool:
        ok = self._send(self.mav.manual_control_encode(target, x, y, z, r, buttons))
        self.sent_manual += ok
        return ok

    def send_heartbeat(self) -> bool:
        ok = self._send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                                  0, 0, mavlink2.MAV_STATE_ACTIVE))
        self.sent_heartbeat += ok
        return ok

    def receive(self) -> list[Any]:
        """Every message waiting on the socket (non-blocking)."""
        out: list[Any] = []
        while True:
            try:
                data, _addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out  # ICMP errors surface here on some systems; nothing to read
            try:
                msgs = self.mav.parse_buffer(data)
            except mavlink2.MAVError:
                continue
            out.extend(msgs or [])

    def close(self) -> None:
        self.sock.close()


def mission_t_of(msg: Any) -> float | None:
    """The value of a ``mission_t`` NAMED_VALUE_FLOAT, else None."""
    if msg.get_type() != "NAMED_VALUE_FLOAT":
        return None
    name = msg.name.decode("ascii", "replace") if isinstance(msg.name, bytes) else str(msg.name)
    if name.rstrip("\x00") != MISSION_T_NAME:
        return None
    return float(msg.value)
