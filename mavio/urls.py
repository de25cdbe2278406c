"""Link URLs: every pymavlink / MAVProxy and MAVSDK spelling, parsed once for every user.

pymavlink (``mavutil.mavlink_connection``) spellings:

- ``udpin:HOST:PORT``     bind HOST:PORT and listen (an empty HOST is every interface, ``0.0.0.0``).
- ``udpout:HOST:PORT``    send to HOST:PORT.
- ``udpbcast:HOST:PORT``  send to HOST:PORT with SO_BROADCAST (e.g. ``udpbcast:192.168.1.255:14550``);
  after the first packet received, only to its sender.
- ``udp:HOST:PORT`` and a bare ``HOST:PORT``: pymavlink's legacy spellings, whose direction is its
  ``input=`` argument: listen by default (mavutil's default and MAVProxy's ``--master``), send for
  an output (MAVProxy opens every ``--out`` with ``input=False``). Each caller says which it is
  (``udp=``): ``formation sim --out 127.0.0.1:14550`` sends, like ``mavproxy.py --out``.
- ``tcp:HOST:PORT``       TCP client.
- ``tcpin:HOST:PORT``     TCP server (one client at a time).
- ``DEVICE[,BAUD]``       serial; DEVICE starts with ``/``; BAUD defaults to 115200 (pymavlink's default).

MAVSDK (``CliArg::parse`` in ``src/mavsdk/core/cli_arg.cpp``) spellings:

- ``udpin://HOST:PORT``   listen; HOST is required (``0.0.0.0`` for every interface), as mavsdk_server
  refuses ``udpin://:14540``.
- ``udpout://HOST:PORT``  send; ``0.0.0.0`` refused (one can listen on every interface, not send to it).
- ``tcpin://HOST:PORT``, ``tcpout://HOST:PORT``: TCP server, client (the same host rules).
- ``udp://HOST:PORT``, ``tcp://HOST:PORT`` (deprecated there): an empty HOST or ``0.0.0.0`` listens
  (``udp://:14540`` = ``udpin://0.0.0.0:14540``), any other HOST sends / connects.
- ``serial://DEVICE:BAUD``, ``serial_flowcontrol://DEVICE:BAUD`` (RTS/CTS): BAUD required.

Every URL parses to a :class:`LinkAddress` whose :attr:`LinkAddress.canonical` spelling (pymavlink's,
``serial_flowcontrol://`` for flow control, which pymavlink cannot spell) parses back to the same
address whatever the caller's ``udp=``. Neither library takes IPv6 literals, and neither does this;
pymavlink's other link types (``mcast:``, ``uds:``, ``ws:``, log files) are refused by name.

Each user keeps its own subset of link kinds (:data:`KINDS`): :func:`parse_url` refuses any other
with what the URL means and what is taken there. Every error is a :class:`mavio.errors.UrlError`
naming the URL (prefixed with ``what``, e.g. the command-line option, when given).
"""

from __future__ import annotations

import argparse
import re
import termios
from collections.abc import Callable, Collection
from dataclasses import dataclass, field

from mavio.errors import UrlError

#: link kinds: what a URL means, whatever its spelling
KINDS = ("udpin", "udpout", "udpbcast", "tcp", "tcpin", "serial")
LISTENING = frozenset({"udpin", "tcpin"})
DEFAULT_BAUD = 115200  # pymavlink's mavlink_connection(baud=115200)

_FORMS = {"udpin": "udpin:HOST:PORT", "udpout": "udpout:HOST:PORT", "udpbcast": "udpbcast:HOST:PORT",
          "tcp": "tcp:HOST:PORT", "tcpin": "tcpin:HOST:PORT", "serial": "DEVICE[,BAUD]"}
_MEANS = {"udpin": "a UDP listener", "udpout": "a UDP output", "udpbcast": "a UDP broadcast output",
          "tcp": "a TCP client", "tcpin": "a TCP server", "serial": "a serial port"}
# pymavlink link types this program does not open
_PYMAVLINK_OTHER = {"mcast": "multicast", "uds": "unix socket", "unix": "unix socket", "ws": "websocket",
                    "wss": "websocket", "wsserver": "websocket server", "csv": "CSV log"}
_MAVSDK = ("udp", "udpin", "udpout", "tcp", "tcpin", "tcpout", "serial", "serial_flowcontrol")
_HOST = re.compile(r"[A-Za-z0-9_.-]+\Z")

# baud rate -> termios speed constant (what this platform's termios has)
SERIAL_BAUDS: dict[int, int] = {b: getattr(termios, f"B{b}") for b in (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000, 2000000)
    if hasattr(termios, f"B{b}")}


@dataclass(frozen=True)
class LinkAddress:
    """A parsed link URL. ``kind``: one of :data:`KINDS`; ``scheme`` and ``text``: as written."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    flow_control: bool = False  # serial RTS/CTS
    scheme: str = field(default="", compare=False)
    text: str = field(default="", compare=False)

    @property
    def endpoint(self) -> tuple[str, int]:
        """(host, port) of a network link."""
        return self.host, self.port

    @property
    def listens(self) -> bool:
        """Whether this end waits for the other one (udpin, tcpin)."""
        return self.kind in LISTENING

    @property
    def canonical(self) -> str:
        """The spelling that parses back to this address (pymavlink's where it has one)."""
        if self.kind == "serial":
            return f"serial_flowcontrol://{self.device}:{self.baud}" if self.flow_control \
                else f"{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.text or self.canonical


def forms(accept: Collection[str]) -> str:
    """The spellings of the ``accept`` kinds, for messages: ``udpout:HOST:PORT or tcp:HOST:PORT``."""
    return " or ".join(_FORMS[k] for k in KINDS if k in accept)


def parse_url(url: str, accept: Collection[str] = KINDS, *, what: str = "", hint: str = "",
              udp: str = "udpin") -> LinkAddress:
    """Parse a link URL (see the module docstring) whose kind is one of ``accept``.

    ``udp``: what ``udp:HOST:PORT`` and a bare ``HOST:PORT`` mean here, ``"udpin"`` (pymavlink's
    default) or ``"udpout"`` (an output, as MAVProxy's ``--out``). ``what`` prefixes every message
    (``--out 'x': ...``); ``hint`` is added in parentheses to the ``expected ...`` messages.
    Raises :class:`UrlError`."""
    if udp not in ("udpin", "udpout"):
        raise ValueError(f"udp must be 'udpin' or 'udpout', got {udp!r}")
    name = f"{what} {url!r}" if what else f"{url!r}"
    tail = f" ({hint})" if hint else ""
    expected = f"expected {forms(accept)}{tail}"
    if not isinstance(url, str):
        raise UrlError(f"{name}: {expected}")
    u = url.strip()
    if not u:
        raise UrlError(f"{name}: empty URL; {expected}")
    addr = _parse_mavsdk(u, name) if "://" in u else _parse_pymavlink(u, name, udp, expected)
    if addr.kind not in accept:
        raise UrlError(f"{name} is {_MEANS[addr.kind]}, not taken here: {expected}")
    return LinkAddress(addr.kind, addr.host, addr.port, addr.device, addr.baud, addr.flow_control,
                       scheme=addr.scheme, text=u)


def url_type(accept: Collection[str] = KINDS, *, udp: str = "udpin", hint: str = "",
             none: bool = False) -> Callable[[str], LinkAddress | None]:
    """An argparse ``type=`` that parses the option's value with :func:`parse_url` (a bad URL is an
    argparse error: exit 2, one line). ``none``: the value ``none`` gives None (the link is off)."""

    def convert(value: str) -> LinkAddress | None:
        if none and value.strip().lower() == "none":
            return None
        try:
            return parse_url(value, accept, hint=hint, udp=udp)
        except UrlError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = "URL"  # argparse names the type in its own messages
    return convert


# -- the two grammars ----------------------------------------------------------------------------

def _port(name: str, s: str, form: str) -> int:
    if not s.isdigit() or not s.isascii():
        raise UrlError(f"{name}: port {s!r} is not an integer (expected {form})")
    port = int(s)
    if not 1 <= port <= 65535:
        raise UrlError(f"{name}: port {port} out of range 1..65535")
    return port


def _host(name: str, host: str, form: str) -> str:
    if not _HOST.match(host):
        raise UrlError(f"{name}: {host!r} is not an IPv4 address or a host name (expected {form})")
    return host


def _network(name: str, kind: str, scheme: str, host: str, port_s: str, form: str) -> LinkAddress:
    port = _port(name, port_s, form)
    if kind in LISTENING:
        if not host:
            raise UrlError(f"{name}: no address to listen on (0.0.0.0 for every interface, 127.0.0.1 "
                           "for this machine only)")
    else:
        if not host:
            raise UrlError(f"{name}: no destination host (expected {form})")
        if host == "0.0.0.0":
            raise UrlError(f"{name}: 0.0.0.0 is every interface: one can listen on it, not send to it "
                           "(use 127.0.0.1 or the other end's address)")
    return LinkAddress(kind, host=_host(name, host, form), port=port, scheme=scheme)


def _split_hostport(name: str, rest: str, form: str) -> tuple[str, str]:
    n = rest.count(":")
    if n == 0:
        raise UrlError(f"{name}: expected {form}")
    if n > 1:
        raise UrlError(f"{name}: expected {form} (one ':' between host and port; IPv6 addresses are not "
                       "supported)")
    host, _, port = rest.partition(":")
    return host, port


def _parse_mavsdk(u: str, name: str) -> LinkAddress:
    scheme, _, rest = u.partition("://")
    if scheme not in _MAVSDK:
        raise UrlError(f"{name}: unknown link type {scheme + '://'!r} (MAVSDK spells udpin://, udpout://, "
                       "udp://, tcpin://, tcpout://, tcp://, serial://)")
    if scheme in ("serial", "serial_flowcontrol"):
        device, sep, baud_s = rest.partition(":")
        if not sep:
            raise UrlError(f"{name}: expected {scheme}://DEVICE:BAUD (MAVSDK needs the baud rate)")
        return _serial(name, device, baud_s, scheme, flow_control=scheme == "serial_flowcontrol")
    host, port_s = _split_hostport(name, rest, f"{scheme}://HOST:PORT")
    if scheme in ("udp", "tcp"):  # MAVSDK: no host or 0.0.0.0 listens, any other host is the far end
        listen = host in ("", "0.0.0.0")
        kind = {("udp", True): "udpin", ("udp", False): "udpout", ("tcp", True): "tcpin",
                ("tcp", False): "tcp"}[(scheme, listen)]
        return _network(name, kind, scheme, "0.0.0.0" if listen else host, port_s, f"{scheme}://HOST:PORT")
    kind = {"udpin": "udpin", "udpout": "udpout", "tcpin": "tcpin", "tcpout": "tcp"}[scheme]
    return _network(name, kind, scheme, host, port_s, f"{scheme}://HOST:PORT")


def _parse_pymavlink(u: str, name: str, udp: str, expected: str) -> LinkAddress:
    for scheme, kind in (("udpin", "udpin"), ("udpout", "udpout"), ("udpbcast", "udpbcast"), ("udp", udp),
                         ("tcpin", "tcpin"), ("tcp", "tcp")):
        if u.startswith(scheme + ":"):
            host, port_s = _split_hostport(name, u[len(scheme) + 1:], f"{scheme}:HOST:PORT")
            if kind in LISTENING and not host:
                host = "0.0.0.0"  # pymavlink binds ('', port): every interface
            return _network(name, kind, scheme, host, port_s, f"{scheme}:HOST:PORT")
    head = u.split(":", 1)[0]
    if head in _PYMAVLINK_OTHER and ":" in u:
        raise UrlError(f"{name}: pymavlink's {head}: links ({_PYMAVLINK_OTHER[head]}) are not supported; "
                       f"{expected}")
    if u.startswith("/"):
        device, sep, baud_s = u.partition(",")
        return _serial(name, device, baud_s if sep else str(DEFAULT_BAUD), "", flow_control=False)
    if re.fullmatch(r"COM\d+(,\d*)?", u, re.IGNORECASE):  # not a host that starts with "com"
        raise UrlError(f"{name}: COM ports are Windows devices and this program runs on POSIX (a serial "
                       "port is /dev/ttyUSB0,57600 or the like)")
    if u.count(":") == 1 and u.rpartition(":")[2].isdigit():  # pymavlink: a bare HOST:PORT is udp
        host, port_s = _split_hostport(name, u, "HOST:PORT")
        return _network(name, udp, "", "0.0.0.0" if udp in LISTENING and not host else host, port_s, "HOST:PORT")
    raise UrlError(f"{name}: unknown link type; {expected}")


def _serial(name: str, device: str, baud_s: str, scheme: str, *, flow_control: bool) -> LinkAddress:
    if not device.startswith("/") or len(device) < 2:
        raise UrlError(f"{name}: serial device {device!r} must be a path (/dev/ttyUSB0)")
    if not (baud_s.isascii() and baud_s.isdigit()):
        raise UrlError(f"{name}: baud rate {baud_s!r} is not an integer")
    baud = int(baud_s)
    if baud not in SERIAL_BAUDS:
        raise UrlError(f"{name}: unsupported baud rate {baud} "
                       f"(supported: {', '.join(map(str, sorted(SERIAL_BAUDS)))})")
    return LinkAddress("serial", device=device, baud=baud, flow_control=flow_control, scheme=scheme or "serial")
