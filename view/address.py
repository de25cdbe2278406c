"""``--view [HOST:]PORT``: where the page is served, with the joystick port's rule.

Loopback (127.0.0.0/8, ``localhost``) unless the command's ``--view-expose`` flag is given: the page shows
where every vehicle is, which is nobody else's business. It is read-only either way (it holds no link);
a command warns when it exposes the page with signing off, as ``--joystick-expose`` does.
"""

from __future__ import annotations

import ipaddress

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
DEFAULT_VIEW = f"{DEFAULT_HOST}:{DEFAULT_PORT}"


class ViewAddressError(ValueError):
    """A ``--view`` value that is malformed, or not loopback without the expose flag."""


def parse_view_address(text: str) -> tuple[str, int]:
    """``"8081"`` -> (127.0.0.1, 8081); ``"0.0.0.0:8080"`` -> ("0.0.0.0", 8080). IPv6 literals are refused."""
    s = text.strip()
    host, sep, port_text = s.rpartition(":")
    if not sep:
        host, port_text = DEFAULT_HOST, s
    if host.count(":") or host.startswith("["):
        raise ViewAddressError(f"--view {text!r}: IPv6 addresses are not supported; give HOST:PORT or PORT")
    if sep and not host:
        raise ViewAddressError(f"--view {text!r}: empty host; give HOST:PORT or PORT")
    if not port_text.isascii() or not port_text.isdigit():
        raise ViewAddressError(f"--view {text!r}: the port must be a number, got {port_text!r}")
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise ViewAddressError(f"--view {text!r}: port {port} is not in 1..65535")
    return host, port


def is_loopback_host(host: str) -> bool:
    """127.0.0.0/8 and ``localhost``; a host name is taken as exposed (it may resolve anywhere)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_view_binding(host: str, expose: bool, flag: str = "--view-expose") -> None:
    """Refuse a non-loopback ``host`` unless ``expose``."""
    if not is_loopback_host(host) and not expose:
        raise ViewAddressError(f"--view {host}: not a loopback address: anyone who can reach it would see every "
                               f"vehicle's position; add {flag} to allow it")


def allowed_view_address(text: str, expose: bool) -> tuple[str, int]:
    """``[HOST:]PORT`` parsed (:func:`parse_view_address`) and checked against the binding rule
    (:func:`check_view_binding`): what every ``--view`` option does with its value."""
    host, port = parse_view_address(text)
    check_view_binding(host, expose)
    return host, port
