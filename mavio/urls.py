"""Link URLs, the pymavlink / MAVProxy spellings, parsed once for every user.

Accepted spellings (surrounding whitespace is ignored):

- ``udpin:HOST:PORT``   bind and listen (``udp:HOST:PORT`` is pymavlink's spelling of the same).
- ``udpout:HOST:PORT``  send to a fixed address.
- ``tcp:HOST:PORT``     connect as a client.
- ``serial:DEVICE:BAUD``, ``serial:DEVICE,BAUD``, ``DEVICE:BAUD`` or ``DEVICE,BAUD`` where DEVICE starts
  with ``/`` or ``COM`` (e.g. ``/dev/ttyUSB0,57600``); BAUD one of :data:`SERIAL_BAUDS`.

HOST is everything up to the last ``:`` (so ``udpin:::1:14550`` is host ``::1``); PORT is 1..65535.
Each user keeps its own subset: :func:`parse_url` takes the schemes it accepts (as written: ``udp`` is
not ``udpin``) and refuses any other with ``expected SCHEME:HOST:PORT`` (or, when every scheme is
accepted, ``unknown link type``). Every error is a :class:`mavio.errors.UrlError` naming the URL
(prefixed with ``what``, e.g. the command-line option, when given).
"""

from __future__ import annotations

import termios
from collections.abc import Collection
from dataclasses import dataclass

from mavio.errors import UrlError

SCHEMES = ("udpin", "udpout", "udp", "tcp", "serial")  # as written; "udp" means udpin
_NETWORK = ("udpin", "udpout", "udp", "tcp")
_FORMS = {"udpin": "udpin:HOST:PORT", "udpout": "udpout:HOST:PORT", "udp": "udp:HOST:PORT",
          "tcp": "tcp:HOST:PORT", "serial": "DEVICE,BAUD"}

# baud rate -> termios speed constant (what this platform's termios has)
SERIAL_BAUDS: dict[int, int] = {b: getattr(termios, f"B{b}") for b in (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000, 2000000)
    if hasattr(termios, f"B{b}")}


@dataclass(frozen=True)
class LinkAddress:
    """A parsed link URL. ``kind``: ``udpin``, ``udpout``, ``tcp`` or ``serial``; ``scheme``: as written."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    scheme: str = ""

    @property
    def endpoint(self) -> tuple[str, int]:
        """(host, port) of a network link."""
        return self.host, self.port


def _scheme_of(u: str) -> str | None:
    for scheme in _NETWORK:
        if u.startswith(scheme + ":"):
            return scheme
    rest = u[len("serial:"):] if u.startswith("serial:") else u
    if rest.startswith("/") or rest.upper().startswith("COM"):
        return "serial"
    return None


def parse_url(url: str, accept: Collection[str] = SCHEMES, *, what: str = "", hint: str = "") -> LinkAddress:
    """Parse a link URL of one of the ``accept`` schemes (see the module docstring).

    ``what`` prefixes every message (``--out 'x': ...``); ``hint`` is added in parentheses to the
    ``expected ...`` messages. Raises :class:`UrlError`."""
    name = f"{what} {url!r}" if what else f"{url!r}"
    tail = f" ({hint})" if hint else ""
    scheme = _scheme_of(url.strip()) if isinstance(url, str) else None
    if scheme is None or scheme not in accept:
        if all(s in accept for s in SCHEMES):
            raise UrlError(f"{name}: unknown link type (use udpin:, udpout:, tcp: or DEVICE,BAUD)")
        raise UrlError(f"{name}: expected {' or '.join(_FORMS[s] for s in SCHEMES if s in accept)}{tail}")
    u = url.strip()
    if scheme != "serial":
        host, sep, port_s = u[len(scheme) + 1:].rpartition(":")
        if not sep or not host:
            raise UrlError(f"{name}: expected {scheme}:HOST:PORT{tail}")
        try:
            port = int(port_s)
        except ValueError:
            raise UrlError(f"{name}: port {port_s!r} is not an integer") from None
        if not 1 <= port <= 65535:
            raise UrlError(f"{name}: port {port} out of range 1..65535")
        return LinkAddress("udpin" if scheme == "udp" else scheme, host=host, port=port, scheme=scheme)
    rest = u[len("serial:"):] if u.startswith("serial:") else u
    for sep in (",", ":"):
        dev, s, baud_s = rest.rpartition(sep)
        if s and dev:
            try:
                baud = int(baud_s)
            except ValueError:
                raise UrlError(f"{name}: baud rate {baud_s!r} is not an integer") from None
            if baud not in SERIAL_BAUDS:
                raise UrlError(f"{name}: unsupported baud rate {baud} "
                               f"(supported: {', '.join(map(str, sorted(SERIAL_BAUDS)))})")
            return LinkAddress("serial", device=dev, baud=baud, scheme="serial")
    raise UrlError(f"{name}: a serial device needs a baud rate, e.g. {rest},57600")
