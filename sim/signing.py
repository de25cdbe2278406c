"""MAVLink 2 signing for the simulated vehicles: mavio's signature check with the vehicle's policy.

Every vehicle's codec is a :class:`SimMAVLink`: :class:`mavio.signing.SignedMAVLink` (the signature
is checked before a stream's timestamp moves; replays and new streams more than a minute behind are
refused) with :data:`mavio.signing.VEHICLE_POLICY` (unsigned or wrongly signed RADIO_STATUS is accepted,
as ArduPilot accepts it from a telemetry radio; nothing else). Refusals are counted by reason in
``reject_reasons``: ``unsigned``, ``bad_signature``, ``replay``. Key files: :mod:`mavio.keys`.
"""

from __future__ import annotations

from mavio.signing import VEHICLE_POLICY, SignedMAVLink


class SimMAVLink(SignedMAVLink):
    """A simulated vehicle's codec (see the module docstring)."""

    policy = VEHICLE_POLICY
