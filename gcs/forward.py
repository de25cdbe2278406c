"""``--forward URL``: relay the swarm to a user interface (QGroundControl on udpout:127.0.0.1:14550).

Every message from every vehicle goes out unchanged (the vehicles' own system ids and sequence
numbers). What comes back is routed by its ``target_system`` to that vehicle's link (0 or no target:
every vehicle), except MANUAL_CONTROL, which becomes human input and never reaches a vehicle.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gcs.links import Link

log = logging.getLogger("gcs.forward")


class Forwarder:
    def __init__(self, vehicle_links: Callable[[int], list[Any]],
                 on_manual_control: Callable[[Any, str, Any], bool]) -> None:
        """``vehicle_links(target)``: the links to send a message for ``target`` to (0 = all)."""
        self.links: list[Link] = []
        self._vehicle_links = vehicle_links
        self._on_manual_control = on_manual_control
        self.relayed_out = 0
        self.routed_in = 0
        self.unroutable_in = 0
        self.manual_control_in = 0

    def add(self, link: Link) -> None:
        self.links.append(link)

    def relay_out(self, msg: Any) -> None:
        """A vehicle's message, to every forward link."""
        if not self.links:
            return
        buf = msg.get_msgbuf()
        for link in self.links:
            link.send_raw(buf)
        self.relayed_out += 1

    def on_message(self, link: Link, msg: Any) -> None:
        """A message from a user interface."""
        if msg.get_type() == "MANUAL_CONTROL":
            self.manual_control_in += 1
            self._on_manual_control(msg, f"forward {link.url}", link)
            return
        target = getattr(msg, "target_system", 0)
        links = self._vehicle_links(target)
        if not links:
            self.unroutable_in += 1
            return
        buf = msg.get_msgbuf()
        for vl in links:
            vl.send_raw(buf, target)
        self.routed_in += 1
