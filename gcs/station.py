"""Links, routing and vehicle discovery of the ground station (no control law here).

Vehicles are told apart by the system id of their autopilot heartbeat (component 1, any type but
GCS). Each vehicle belongs to the link its first heartbeat came on; the same system id heard on a
second link is a start-up error naming both links, never a silent merge (after start-up such
packets are dropped and counted).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs import telemetry
from gcs.commands import Commander
from gcs.forward import Forwarder
from gcs.human import HumanInput
from gcs.links import Link, open_link
from gcs.types import PayloadSender
from gcs.vehicle import FIELD_MESSAGE_IDS, MAV_TYPE_GCS, VehicleState
from mavio.geo import TangentPlane
from mavio.urls import LinkAddress

log = logging.getLogger("gcs.station")

MAV_TYPE_GCS_HEARTBEAT = (MAV_TYPE_GCS, 8, 0, 0, 4)  # type GCS, autopilot INVALID, mode 0, 0, ACTIVE


class StartupError(RuntimeError):
    """The ground station cannot start: links, missing or duplicate vehicles."""


class GroundStation:
    def __init__(self, system_ids: tuple[int, ...], plane: TangentPlane, gcs_sysid: int = 255,
                 local_offsets: tuple[tuple[float, float, float], ...] | None = None,
                 human: HumanInput | None = None, commander: Commander | None = None,
                 tlog: Any | None = None, event: Callable[[str], None] | None = None,
                 key: bytes | None = None) -> None:
        telemetry.warm_up()  # the receive and send kernels, now: never on the first datagram inside the loop
        self.system_ids = tuple(system_ids)
        self.plane = plane
        self.gcs_sysid = gcs_sysid
        self.local_offsets = local_offsets
        self.human = human
        self.commander = commander or Commander()
        self.tlog = tlog
        self.key = key  # MAVLink 2 signing on every link (None: unsigned)
        self.event = event or (lambda s: log.info(s))
        self.links: list[Link] = []
        self.joystick_links: list[Link] = []
        self.by_sysid: dict[int, VehicleState] = {}
        self.conflicts: list[str] = []
        self.unknown_sysids: dict[int, str] = {}
        self.duplicate_packets = 0
        self.unknown_packets = 0  # from system ids that are not (yet) a vehicle of ours
        self.foreign_acks = 0  # COMMAND_ACK addressed to another ground station
        self.forwarder = Forwarder(self._links_for_target, self._manual_control)
        self._tasks: list[asyncio.Task] = []
        # mission time (s since engagement) and the leader's clock (ms), None before engagement;
        # sent back to every MANUAL_CONTROL sender as NAMED_VALUE_FLOAT "mission_t" so that a
        # scripted joystick (formation joystick --clock gcs) follows the mission clock
        self.mission_clock: Callable[[], tuple[float, int] | None] = lambda: None
        self.started = False  # after start-up, conflicts no longer abort

    # -- links --------------------------------------------------------------------------------
    def _link_id(self) -> int:
        return len(self.links) + len(self.joystick_links) + len(self.forwarder.links)

    async def open_vehicle_links(self, urls: Sequence[str | LinkAddress]) -> None:
        for url in urls:
            link = await open_link(url, self.gcs_sysid, None, self.tlog, key=self.key, link_id=self._link_id())
            self.links.append(self.attach_vehicle_link(link))

    def attach_vehicle_link(self, link: Link) -> Link:
        """Route a link's messages to the vehicles (objects to on_message, the hot telemetry as values)."""
        link.on_message = self._on_vehicle_message
        link.on_fields = self._on_vehicle_fields
        link.field_ids = FIELD_MESSAGE_IDS
        link.fast_lane = not self.forwarder.links  # a forward link relays message objects
        return link

    async def open_joystick(self, url: str | LinkAddress) -> None:
        self.joystick_links.append(await open_link(url, self.gcs_sysid, self._on_joystick_message, self.tlog,
                                                   key=self.key, link_id=self._link_id()))

    async def open_forward(self, url: str | LinkAddress) -> None:
        # an output, as MAVProxy's --out: udp:HOST:PORT and a bare HOST:PORT send
        link = await open_link(url, self.gcs_sysid, self.forwarder.on_message, self.tlog, key=self.key,
                               link_id=self._link_id(), udp="udpout")
        self.forwarder.add(link)
        for vehicle_link in self.links:
            vehicle_link.fast_lane = False

    def link_stats(self) -> dict[str, dict[str, int]]:
        return {link.url: link.stats() for link in self.links + self.joystick_links + self.forwarder.links}

    def rejected_counters(self) -> dict[str, int]:
        """Every input refused so far, by reason (also written to events.log and summary.json)."""
        out: dict[str, int] = {"undecodable": 0, "signing_unsigned": 0, "signing_bad_signature": 0,
                               "signing_replay": 0}
        for link in self.links + self.joystick_links + self.forwarder.links:
            st = link.stats()
            # BAD_DATA includes every signing refusal: count those under their own reason only
            signing = st["rx_signing_unsigned"] + st["rx_signing_bad_signature"] + st["rx_signing_replay"]
            out["undecodable"] += max(st["rx_bad"] - signing, 0)
            out["signing_unsigned"] += st["rx_signing_unsigned"]
            out["signing_bad_signature"] += st["rx_signing_bad_signature"]
            out["signing_replay"] += st["rx_signing_replay"]
            out["signing_unverifiable"] = out.get("signing_unverifiable", 0) + st["rx_signing_unverifiable"]
        out["invalid_values"] = sum(v.rejected_total for v in self.by_sysid.values())
        out["unknown_system"] = self.unknown_packets
        out["duplicate_system"] = self.duplicate_packets
        out["foreign_ack"] = self.foreign_acks
        out["unmatched_ack"] = self.commander.unmatched_acks
        out["unroutable_from_ui"] = self.forwarder.unroutable_in
        if self.human is not None:
            out["manual_control_sender"] = self.human.rejected_sender
            out["manual_control_target"] = self.human.rejected_target
            out["manual_control_value"] = self.human.rejected_value
        out["total"] = sum(out.values())
        return out

    def start_heartbeat(self) -> None:
        self._tasks.append(asyncio.create_task(self._heartbeat(), name="gcs-heartbeat"))

    HEARTBEAT_SLICES = 10  # 1 Hz to every link, sent a tenth of the links at a time

    async def _heartbeat(self) -> None:
        # in slices, so that 200 links do not cost one 1 ms burst (as long as a whole telemetry frame's
        # worth of receiving) once a second
        hb = mavlink2.MAVLink_heartbeat_message(*MAV_TYPE_GCS_HEARTBEAT, 3)
        for link in self.links:  # the first one to every link at once: a udpout vehicle learns our address from it
            link.send(hb)
        await asyncio.sleep(1.0)
        while True:
            links = list(self.links)
            for k in range(self.HEARTBEAT_SLICES):
                for link in links[k::self.HEARTBEAT_SLICES]:
                    link.send(hb)
                await asyncio.sleep(1.0 / self.HEARTBEAT_SLICES)

    def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for link in self.links + self.joystick_links + self.forwarder.links:
            link.close()

    # -- routing ------------------------------------------------------------------------------
    def _links_for_target(self, target: int) -> list[PayloadSender]:
        if target == 0:
            return list(self.links)
        v = self.by_sysid.get(target)
        return [v.link] if v is not None else []

    def _manual_control(self, msg: Any, source: str, link: Link | None = None) -> bool:
        accepted = self.human.handle(msg, source) if self.human is not None else False
        clock = self.mission_clock()
        if link is not None and clock is not None:
            t, boot_ms = clock
            link.send(mavlink2.MAVLink_named_value_float_message(boot_ms & 0xFFFFFFFF, b"mission_t", t))
        return accepted

    def _on_joystick_message(self, link: Link, msg: Any) -> None:
        if msg.get_type() == "MANUAL_CONTROL":
            self._manual_control(msg, f"joystick {link.url}", link)

    def _on_vehicle_fields(self, link: Link, msgid: int, src: int, comp: int, seq: int, values: tuple) -> bool:
        """Position and attitude of a known vehicle on its own link, as values (no message object; about
        a third of the cost). Anything else, or a forward link that needs the object, goes through
        :meth:`_on_vehicle_message`."""
        v = self.by_sysid.get(src)
        if v is None or v.link is not link or v.wants_messages or self.forwarder.links:
            return False
        v.handle_fields(msgid, comp, seq, values, time.monotonic())
        return True

    def _on_vehicle_message(self, link: Link, msg: Any) -> None:
        src = msg.get_srcSystem()
        mtype = msg.get_type()
        if src == self.gcs_sysid:
            return
        v = self.by_sysid.get(src)
        if v is None:
            if mtype != "HEARTBEAT" or msg.get_srcComponent() != 1 or msg.type == MAV_TYPE_GCS:
                if src not in self.system_ids:
                    self.unknown_packets += 1
                return
            if src not in self.system_ids:
                self.unknown_packets += 1
                if src not in self.unknown_sysids:
                    self.unknown_sysids[src] = link.url
                    self.event(f"ignoring system {src} on {link.url}: not in vehicles.system_ids "
                               f"{list(self.system_ids)}")
                return
            offset = None
            if self.local_offsets is not None:
                offset = np.asarray(self.local_offsets[self.system_ids.index(src)], dtype=float)
            v = VehicleState(src, link, self.plane, offset)
            self.by_sysid[src] = v
            table, row = v.fleet_row
            if table is link.fleet_table():  # from now on the receive kernel applies its hot telemetry
                link.route_vehicle(src, row)
            self.event(f"vehicle {src} found on {link.url} (autopilot {msg.autopilot}, type {msg.type})")
        elif v.link is not link:
            self.duplicate_packets += 1
            if mtype == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type != MAV_TYPE_GCS:
                text = (f"system id {src} is on two links: {v.link.url} and {link.url}")
                if text not in self.conflicts:
                    self.conflicts.append(text)
                    self.event(("error: " if not self.started else "warning: ") + text)
            return
        if mtype == "COMMAND_ACK":
            target = getattr(msg, "target_system", 0)
            if target in (0, self.gcs_sysid):
                self.commander.handle_ack(src, msg)
            else:
                self.foreign_acks += 1
        if msg.get_srcComponent() == 1 or mtype != "HEARTBEAT":
            v.handle(msg, time.monotonic())
        self.forwarder.relay_out(msg)

    # -- discovery ----------------------------------------------------------------------------
    async def discover(self, timeout_s: float, poll_s: float = 0.05) -> list[VehicleState]:
        """Wait for a heartbeat of every configured system id; vehicles in config order."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        settle_until: float | None = None
        while True:
            if self.conflicts:
                raise StartupError("; ".join(self.conflicts))
            missing = [s for s in self.system_ids if s not in self.by_sysid]
            if not missing:
                # listen a little longer so that a duplicate on another link is seen at start-up
                settle_until = settle_until or loop.time() + 1.5
                if loop.time() >= settle_until:
                    break
            elif loop.time() > deadline:
                heard = ", ".join(f"{s} on {v.link.url}" for s, v in sorted(self.by_sysid.items())) or "none"
                raise StartupError(f"no heartbeat within {timeout_s:g} s from system id(s) {missing} "
                                   f"on {', '.join(link.url for link in self.links)} (heard: {heard})")
            await asyncio.sleep(poll_s)
        return [self.by_sysid[s] for s in self.system_ids]
