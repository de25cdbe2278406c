"""Link URLs (mavio.urls): every pymavlink and MAVSDK spelling, its meaning, its canonical round trip, the
errors; and the link kinds the parser accepts really work as ground-station links (tcpin, udpbcast)."""

from __future__ import annotations

import asyncio
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.links import open_link
from mavio.errors import UrlError
from mavio.urls import KINDS, LinkAddress, parse_url

A = LinkAddress

# (url, udp= of the caller, the address it means)
SPELLINGS = [
    # pymavlink / MAVProxy
    ("udpin:127.0.0.1:14600", "udpin", A("udpin", host="127.0.0.1", port=14600)),
    ("udpin:0.0.0.0:14550", "udpout", A("udpin", host="0.0.0.0", port=14550)),
    ("udpin::14550", "udpin", A("udpin", host="0.0.0.0", port=14550)),  # pymavlink binds ('', port)
    ("udpout:localhost:14540", "udpin", A("udpout", host="localhost", port=14540)),
    ("udpbcast:192.168.1.255:14550", "udpin", A("udpbcast", host="192.168.1.255", port=14550)),
    ("udp:0.0.0.0:14550", "udpin", A("udpin", host="0.0.0.0", port=14550)),  # mavutil's input=True
    ("udp:127.0.0.1:14550", "udpout", A("udpout", host="127.0.0.1", port=14550)),  # MAVProxy --out
    ("127.0.0.1:14550", "udpin", A("udpin", host="127.0.0.1", port=14550)),
    ("127.0.0.1:14550", "udpout", A("udpout", host="127.0.0.1", port=14550)),  # sim_vehicle.py's --out
    ("tcp:127.0.0.1:5760", "udpin", A("tcp", host="127.0.0.1", port=5760)),
    ("tcpin:0.0.0.0:5760", "udpin", A("tcpin", host="0.0.0.0", port=5760)),
    ("tcpin::5760", "udpin", A("tcpin", host="0.0.0.0", port=5760)),
    ("  udpout:10.0.0.2:1 \n", "udpin", A("udpout", host="10.0.0.2", port=1)),
    ("/dev/ttyUSB0", "udpin", A("serial", device="/dev/ttyUSB0", baud=115200)),  # pymavlink's default baud
    ("/dev/ttyUSB0,57600", "udpin", A("serial", device="/dev/ttyUSB0", baud=57600)),
    # MAVSDK
    ("udp://:14540", "udpout", A("udpin", host="0.0.0.0", port=14540)),
    ("udp://0.0.0.0:14540", "udpout", A("udpin", host="0.0.0.0", port=14540)),
    ("udp://127.0.0.1:14540", "udpin", A("udpout", host="127.0.0.1", port=14540)),  # not host //127.0.0.1
    ("udpin://0.0.0.0:14540", "udpin", A("udpin", host="0.0.0.0", port=14540)),
    ("udpout://127.0.0.1:14580", "udpin", A("udpout", host="127.0.0.1", port=14580)),
    ("tcp://:5760", "udpin", A("tcpin", host="0.0.0.0", port=5760)),
    ("tcp://127.0.0.1:5760", "udpin", A("tcp", host="127.0.0.1", port=5760)),
    ("tcpin://0.0.0.0:5760", "udpin", A("tcpin", host="0.0.0.0", port=5760)),
    ("tcpout://10.1.2.3:5760", "udpin", A("tcp", host="10.1.2.3", port=5760)),
    ("serial:///dev/ttyACM0:115200", "udpin", A("serial", device="/dev/ttyACM0", baud=115200)),
    ("serial_flowcontrol:///dev/ttyS1:921600", "udpin", A("serial", device="/dev/ttyS1", baud=921600,
                                                           flow_control=True)),
]


@pytest.mark.parametrize("url, udp, want", SPELLINGS)
def test_every_spelling_means_what_its_library_means_and_round_trips(url, udp, want):
    got = parse_url(url, udp=udp)
    assert got == want
    assert got.text == url.strip()
    canon = got.canonical
    for ctx in ("udpin", "udpout"):  # the canonical spelling means the same whoever reads it
        again = parse_url(canon, udp=ctx)
        assert again == got and again.canonical == canon


def test_every_kind_has_a_spelling_in_the_table():
    assert {w.kind for _, _, w in SPELLINGS} == set(KINDS)


@pytest.mark.parametrize("url, message", [
    ("udpout:127.0.0.1:x", r"^'udpout:127.0.0.1:x': port 'x' is not an integer \(expected udpout:HOST:PORT\)$"),
    ("tcp:127.0.0.1:70000", r"port 70000 out of range 1\.\.65535"),
    ("udpin:127.0.0.1:0", r"port 0 out of range"),
    ("udpout::14540", r"^'udpout::14540': no destination host \(expected udpout:HOST:PORT\)$"),
    ("udpout:0.0.0.0:14540", r"0\.0\.0\.0 is every interface: one can listen on it, not send to it"),
    ("udpout://0.0.0.0:14540", r"0\.0\.0\.0 is every interface"),
    ("udpin://:14540", r"no address to listen on \(0\.0\.0\.0 for every interface"),  # as mavsdk_server
    ("udp:14550", r"^'udp:14550': expected udp:HOST:PORT$"),
    ("udpin:::1:14550", r"IPv6 addresses are not supported"),
    ("udp://[::1]:14540", r"IPv6 addresses are not supported"),
    ("udpout:host name:5", r"'host name' is not an IPv4 address or a host name"),
    ("serial:///dev/ttyUSB0", r"expected serial://DEVICE:BAUD \(MAVSDK needs the baud rate\)"),
    ("/dev/ttyUSB0,fast", r"baud rate 'fast' is not an integer"),
    ("/dev/ttyUSB0,1234", r"unsupported baud rate 1234 \(supported: 9600, "),
    ("COM3,57600", r"COM ports are Windows devices"),
    ("mcast:239.255.145.50:14550", r"pymavlink's mcast: links \(multicast\) are not supported"),
    ("http://x", r"^'http://x': unknown link type 'http://' \(MAVSDK spells udpin://"),
    ("flight.tlog", r"^'flight.tlog': unknown link type; expected udpin:HOST:PORT or "),
    ("", r"empty URL"),
])
def test_bad_urls_name_the_url_and_the_problem(url, message):
    with pytest.raises(UrlError, match=message):
        parse_url(url)


def test_each_user_keeps_its_own_subset_and_says_what_the_url_is():
    assert parse_url("udpout:h:5", ("udpout",), what="--out").endpoint == ("h", 5)
    assert parse_url("udp://h:5", ("udpout",)).kind == "udpout"
    with pytest.raises(UrlError, match=r"^--out 'udpin:h:5' is a UDP listener, not taken here: "
                                       r"expected udpout:HOST:PORT$"):
        parse_url("udpin:h:5", ("udpout",), what="--out")
    with pytest.raises(UrlError, match=r"^--to '/dev/ttyUSB0' is a serial port, not taken here: "
                                       r"expected udpout:HOST:PORT \(listens with udpin\)$"):
        parse_url("/dev/ttyUSB0", ("udpout",), what="--to", hint="listens with udpin")
    with pytest.raises(UrlError, match=r"^--out None: expected udpout:HOST:PORT$"):
        parse_url(None, ("udpout",), what="--out")  # type: ignore[arg-type]
    with pytest.raises(UrlError, match=r"expected udpin:HOST:PORT or tcp:HOST:PORT or DEVICE\[,BAUD\]$"):
        parse_url("udpout:h:5", ("udpin", "tcp", "serial"))


# -- the ground station opens what the parser accepts --------------------------------------------

def _heartbeat():
    return mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)


def _vehicle_frame(sysid: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return bytes(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav))


def test_tcpin_link_serves_one_client_at_a_time_and_takes_the_next():
    async def main():
        got = []
        link = await open_link("tcp://:5761", on_message=lambda lk, m: got.append(m.get_srcSystem()))
        assert link.address.kind == "tcpin"
        r1, w1 = await asyncio.open_connection("127.0.0.1", 5761)
        await asyncio.sleep(0.2)
        r2, w2 = await asyncio.open_connection("127.0.0.1", 5761)  # refused: one client at a time
        w1.write(_vehicle_frame(7))
        await w1.drain()
        link.send(_heartbeat())
        data1 = await asyncio.wait_for(r1.read(100), 5)
        data2 = await asyncio.wait_for(r2.read(100), 5)  # closed by the link: EOF, no bytes
        w1.close()
        await asyncio.sleep(0.3)
        dropped = link.tx_dropped
        link.send(_heartbeat())  # no client: dropped and counted
        assert link.tx_dropped == dropped + 1
        r3, w3 = await asyncio.open_connection("127.0.0.1", 5761)
        await asyncio.sleep(0.2)
        w3.write(_vehicle_frame(9))
        await w3.drain()
        link.send(_heartbeat())
        data3 = await asyncio.wait_for(r3.read(100), 5)
        await asyncio.sleep(0.2)
        w3.close()
        w2.close()
        link.close()
        return got, data1, data2, data3, link.reconnects

    got, data1, data2, data3, reconnects = asyncio.run(main())
    assert got == [7, 9]
    assert data1[:1] == b"\xfd" and data3[:1] == b"\xfd"  # MAVLink 2 heartbeats from the ground station
    assert data2 == b""
    assert reconnects == 1


def test_udpbcast_link_broadcasts_then_locks_on_to_the_first_sender():
    first = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    first.bind(("127.0.0.1", 0))
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    for s in (first, other):
        s.settimeout(5)

    async def main():
        got = []
        link = await open_link(f"udpbcast:127.0.0.1:{first.getsockname()[1]}",
                               on_message=lambda lk, m: got.append(m.get_srcSystem()))
        link.send(_heartbeat())  # before any packet: to the broadcast address (here loopback)
        data, src = await asyncio.to_thread(first.recvfrom, 1000)
        other.sendto(_vehicle_frame(3), src)  # the first sender wins
        await asyncio.sleep(0.3)
        first.sendto(_vehicle_frame(4), src)  # no longer heard: the socket is connected to `other`
        await asyncio.sleep(0.3)
        link.send(_heartbeat())
        locked, _ = await asyncio.to_thread(other.recvfrom, 1000)
        first.settimeout(0.3)
        try:
            stray = first.recv(1000)
        except TimeoutError:
            stray = b""
        link.close()
        return got, data, locked, stray, link.peer

    try:
        got, data, locked, stray, peer = asyncio.run(main())
    finally:
        port_other = other.getsockname()[1]
        first.close()
        other.close()
    assert data[:1] == b"\xfd" and locked[:1] == b"\xfd"
    assert got == [3]
    assert stray == b""
    assert peer == ("127.0.0.1", port_other)


@pytest.mark.parametrize("spelling, baud, rtscts", [
    ("{dev}", 115200, False),  # pymavlink's default baud
    ("serial://{dev}:57600", 57600, False),
    ("serial_flowcontrol://{dev}:921600", 921600, True),
])
def test_serial_spellings_open_the_tty_at_their_baud_and_flow_control(spelling, baud, rtscts):
    import os
    import termios

    from mavio.urls import SERIAL_BAUDS

    master, slave = os.openpty()
    dev = os.ttyname(slave)

    async def main():
        got = []
        link = await open_link(spelling.format(dev=dev), on_message=lambda lk, m: got.append(m.get_srcSystem()))
        attrs = termios.tcgetattr(link._fd)
        os.write(master, _vehicle_frame(5))
        await asyncio.sleep(0.2)
        link.close()
        return got, attrs

    try:
        got, attrs = asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)
    assert got == [5]
    assert attrs[4] == attrs[5] == SERIAL_BAUDS[baud]
    assert bool(attrs[2] & termios.CRTSCTS) == rtscts


def test_a_scenarios_vehicle_links_are_checked_by_the_loader(tmp_path):
    from pathlib import Path

    from scenario import ConfigError, load_scenario

    src = (Path(__file__).resolve().parents[1] / "configs" / "scenario1.yaml").read_text()
    good = src.replace("  count: 5\n", "  count: 5\n  links: [udpout:127.0.0.1:14540, 'udp://127.0.0.1:14541', "
                                       "'tcp://10.0.0.3:5760', 'tcpin:0.0.0.0:5770', /dev/ttyUSB0]\n")
    (tmp_path / "good.yaml").write_text(good)
    assert len(load_scenario(tmp_path / "good.yaml").vehicles.links) == 5
    (tmp_path / "bad.yaml").write_text(good.replace("'udp://127.0.0.1:14541'", "'udp:14541'"))
    with pytest.raises(ConfigError, match=r"vehicles\.links\[1\].*'udp:14541': expected udp:HOST:PORT"):
        load_scenario(tmp_path / "bad.yaml")


def test_hosts_that_start_with_com_are_hosts_and_com_ports_are_refused() -> None:
    for url in ("computer:14550", "commander.local:14550", "udpout:compute1:14550"):
        assert parse_url(url).host == url.rsplit(":", 2)[-2], url
    for url in ("COM3", "com4,57600"):
        with pytest.raises(UrlError, match="COM ports are Windows devices"):
            parse_url(url)
    with pytest.raises(UrlError, match=r"baud rate '²' is not an integer"):
        parse_url("/dev/ttyS0,²")  # a digit to str.isdigit, not to int()


def test_a_serial_device_that_is_not_a_tty_is_a_link_error_naming_it() -> None:
    from mavio.errors import LinkError

    with pytest.raises(LinkError, match=r"/dev/null,57600: cannot open: /dev/null is not a serial port"):
        asyncio.run(open_link("/dev/null,57600"))
