"""COMMAND_LONG with acknowledgement: register the matcher, then send, then await with a timeout.

A command is retried (with ``confirmation`` incremented, as the spec asks) a bounded number of
times when no ACK arrives, or when the vehicle answers TEMPORARILY_REJECTED; IN_PROGRESS extends
the wait. Anything else but ACCEPTED raises :class:`CommandError` naming the vehicle, the command and
the result. Commands to one vehicle are serialized so that ACKs cannot be confused.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.types import MessageSender

log = logging.getLogger("gcs.commands")

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_IN_PROGRESS = 5
IN_PROGRESS_WAIT_FACTOR = 10.0  # after IN_PROGRESS, wait this many timeouts for the final ACK


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD_{command}"


def result_name(result: int | None) -> str:
    if result is None:
        return "no ACK"
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT_{result}"


class CommandError(RuntimeError):
    """A command the vehicle refused, or never acknowledged (``result`` is None then)."""

    def __init__(self, vehicle: int, command: int, result: int | None, attempts: int = 1,
                 detail: str = "") -> None:
        self.vehicle = vehicle
        self.command = command
        self.result = result
        self.attempts = attempts
        msg = (f"vehicle {vehicle}: {command_name(command)} ({command}) failed: {result_name(result)}"
               f" after {attempts} attempt{'s' if attempts != 1 else ''}")
        super().__init__(msg + (f" ({detail})" if detail else ""))


class CommandTimeoutError(CommandError, TimeoutError):
    """No COMMAND_ACK within the timeout on any attempt."""


class Commander:
    """Sends COMMAND_LONG and matches COMMAND_ACK by (vehicle system id, command id)."""

    def __init__(self, timeout_s: float = 1.0, retries: int = 3, target_component: int = 1) -> None:
        self.timeout_s = timeout_s
        self.retries = retries
        self.target_component = target_component
        self._pending: dict[tuple[int, int], asyncio.Future] = {}
        self._locks: dict[int, asyncio.Lock] = {}
        self.sent = 0
        self.unmatched_acks = 0

    def handle_ack(self, sysid: int, msg: Any) -> None:
        """Feed every COMMAND_ACK received from system ``sysid``."""
        fut = self._pending.get((sysid, msg.command))
        if fut is None or fut.done():
            self.unmatched_acks += 1
            return
        fut.set_result(msg)

    async def command(self, link: MessageSender, sysid: int, command: int, params: tuple[float, ...] = (),
                      timeout_s: float | None = None, retries: int | None = None) -> Any:
        """Send a COMMAND_LONG; return its ACCEPTED ack or raise CommandError."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"COMMAND_LONG takes 7 parameters, got {len(params)}")
        timeout = self.timeout_s if timeout_s is None else timeout_s
        n_tries = 1 + (self.retries if retries is None else retries)
        lock = self._locks.setdefault(sysid, asyncio.Lock())
        async with lock:
            last_result: int | None = None
            for attempt in range(n_tries):
                loop = asyncio.get_running_loop()
                fut = loop.create_future()
                key = (sysid, command)
                self._pending[key] = fut  # matcher first, then send
                try:
                    link.send(mavlink2.MAVLink_command_long_message(
                        sysid, self.target_component, command, min(attempt, 255), *p))
                    self.sent += 1
                    deadline = loop.time() + timeout
                    while True:
                        remaining = deadline - loop.time()
                        try:
                            ack = await asyncio.wait_for(asyncio.shield(fut), max(remaining, 0.0))
                        except TimeoutError:
                            ack = None
                            break
                        if ack.result == MAV_RESULT_IN_PROGRESS:
                            fut = loop.create_future()
                            self._pending[key] = fut
                            deadline = loop.time() + IN_PROGRESS_WAIT_FACTOR * timeout  # long operation
                            continue
                        break
                finally:
                    self._pending.pop(key, None)
                if ack is None:
                    log.debug("vehicle %d: %s: no ACK (attempt %d/%d)", sysid, command_name(command),
                              attempt + 1, n_tries)
                    continue
                last_result = ack.result
                if ack.result == MAV_RESULT_ACCEPTED:
                    return ack
                if ack.result == MAV_RESULT_TEMPORARILY_REJECTED and attempt + 1 < n_tries:
                    await asyncio.sleep(timeout / 2)
                    continue
                raise CommandError(sysid, command, ack.result, attempt + 1)
            if last_result is None:
                raise CommandTimeoutError(sysid, command, None, n_tries, f"timeout {timeout} s each")
            raise CommandError(sysid, command, last_result, n_tries)
