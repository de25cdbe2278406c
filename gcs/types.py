"""The seams of the ground station, as protocols: what a collaborator must offer, not which class it is.

:class:`gcs.links.Link` implements every one; tests inject stand-ins (fake vehicles, recorders) through them.
A message is a pymavlink message object (``MAVLink_message`` subclasses carry their fields as dynamic
attributes, so they stay ``Any`` here).
"""

from __future__ import annotations

from typing import Any, Protocol


class MessageSender(Protocol):
    """Sends MAVLink messages to one peer (a vehicle, a user interface)."""

    url: str

    def send(self, msg: Any) -> bytes:
        """Encode (sign, if the link signs) and send one message; returns the frame sent."""
        ...


class PayloadSender(MessageSender, Protocol):
    """Also sends payloads packed in wire order (the setpoint fast path) and raw frames (forwarding)."""

    def send_payload(self, msgid: int, payload: bytes, target: int = 0) -> bytes:
        ...

    def send_raw(self, buf: bytes, target: int | None = None) -> None:
        ...
