"""The UDP side of ``formation joystick``: one MAVLink 2 codec over our own socket.

One ``pymavlink`` MAVLink object per link (no process-global dialect state), sending to the
ground station's ``udpout:HOST:PORT`` address and reading its replies (``mission_t``) from the
same socket. Optional MAVLink 2 signing with a 32-byte key.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import stat
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MAV_COMP_ID_MISSIONPLANNER = 190
MISSION_T_NAME = "mission_t"
# signing timestamps count 10 us units since 2015-01-01 00:00 UTC
SIGNING_EPOCH_S = 1420070400


class LinkError(ValueError):
    """A bad --to URL or key file, or a socket that cannot be opened."""


@dataclass(frozen=True)
class Destination:
    host: str
    port: int


def parse_to_url(url: str) -> Destination:
    """``udpout:HOST:PORT`` (the ground station listens with udpin)."""
    scheme, _, rest = url.partition(":")
    host, _, port_s = rest.rpartition(":")
    if scheme != "udpout" or not host or not port_s:
        raise LinkError(f"--to {url!r}: expected udpout:HOST:PORT (the ground station listens with udpin)")
    try:
        port = int(port_s)
    except ValueError:
        raise LinkError(f"--to {url!r}: port must be an integer") from None
    if not 1 <= port <= 65535:
        raise LinkError(f"--to {url!r}: port must be in 1..65535")
    return Destination(host, port)


def load_key(path: str | Path) -> bytes:
    """A signing key file: exactly 32 raw bytes, or 64 hex digits (the ground station's reader: one format)."""
    from gcs.links import LinkError as GcsLinkError
    from gcs.links import load_signing_key

    try:
        return load_signing_key(str(path))
    except GcsLinkError as exc:
        raise LinkError(str(exc)) from exc


def key_file_is_private(path: str | Path) -> bool:
    """False when group or others may read the key file (worth a warning)."""
    try:
        return not (os.stat(path).st_mode & (stat.S_IRWXG | stat.S_IRWXO))
    except OSError:
        return True


def signing_timestamp(wall_s: float | None = None) -> int:
    now = time.time() if wall_s is None else wall_s
    return int(max(now - SIGNING_EPOCH_S, 0.0) * 100_000)


class _SocketFile:
    """The ``file`` of a pymavlink codec: each write is one datagram to the destination."""

    def __init__(self, sock: socket.socket, addr: tuple[str, int]) -> None:
        self.sock = sock
        self.addr = addr

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.addr)


class JoystickLink:
    """MANUAL_CONTROL + HEARTBEAT out, NAMED_VALUE_FLOAT ``mission_t`` in."""

    def __init__(self, url: str, sysid: int = 255, compid: int = MAV_COMP_ID_MISSIONPLANNER,
                 key: bytes | None = None, link_id: int = 0) -> None:
        dest = parse_to_url(url)
        try:
            infos = socket.getaddrinfo(dest.host, dest.port, socket.AF_INET, socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise LinkError(f"--to {url!r}: cannot resolve {dest.host!r}: {exc.strerror}") from exc
        addr = infos[0][4][:2]
        self.addr: tuple[str, int] = (str(addr[0]), int(addr[1]))
        self.url = url
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # stay on loopback when the ground station is local; otherwise any interface
        local = "127.0.0.1" if ipaddress.ip_address(self.addr[0]).is_loopback else "0.0.0.0"
        try:
            self.sock.bind((local, 0))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"--to {url!r}: cannot open a UDP socket: {exc.strerror or exc}") from exc
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(_SocketFile(self.sock, self.addr), srcSystem=sysid, srcComponent=compid)
        self.signed = key is not None
        if key is not None:
            # what mavutil's setup_signing does, on our own codec object
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = signing_timestamp()
            # replies (mission_t) may come unsigned; they only pace the script
            self.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True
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
