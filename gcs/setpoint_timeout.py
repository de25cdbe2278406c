"""Each vehicle's own setpoint timeout: set before arming, confirmed, restored after landing.

A vehicle that gets no new velocity setpoint for ``safety.setpoint_timeout_s`` stops by itself (what
keeps the fleet safe when the ground station dies): ``GUID_TIMEOUT`` on ArduPilot, ``COM_OF_LOSS_T`` on
PX4 (both REAL32 seconds; :attr:`gcs.adapters.Autopilot.setpoint_timeout_param`).

- Before arming, for every vehicle: read the current value and remember it, PARAM_SET the scenario's
  value, confirm it by the PARAM_VALUE echo and a read back (:meth:`gcs.adapters.Autopilot.set_param`).
  If any vehicle's value cannot be set or confirmed (refused, out of range, no answer, reads back
  another value) the ground station refuses to fly: nothing is armed (exit code 3).
- ``--keep-setpoint-timeout``: nothing is set; each vehicle's own value is read and judged by
  ``control.checks.physical_findings(check_spec(scenario), setpoint_timeout_s=value)``; a failed finding (or a value
  that cannot be read) refuses the flight, naming the value and the check.
- After landing and disarm (a completed mission or an abort that landed them), every vehicle whose
  value was touched gets its remembered value back, confirmed the same way. A vehicle still armed keeps
  the scenario's value (it may still be flying on it). Restore failures are logged, never fatal.
- Re-attach (vehicles found armed): read, remember, set the scenario's value while they are held and
  landed (failures logged: they must come down anyway), restore after landing.

Where a parameter chooses what the stop is (PX4's ``COM_OBL_RC_ACT``,
:attr:`gcs.adapters.Autopilot.loss_action_param`; PX4's default 0 flies home without RC), it is set to
the stop-and-hold value the same way, right after the timeout, and restored with it; with
``--keep-setpoint-timeout`` a vehicle whose own action is not that value is refused.

``summary()`` goes to summary.json as ``setpoint_timeout``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from gcs.adapters import Autopilot, ParamError
from gcs.vehicle import VehicleState
from scenario import Scenario

if TYPE_CHECKING:
    from control.checks import Finding


class SetpointTimeoutError(RuntimeError):
    """The flight is refused: some vehicle's setpoint timeout is not the one it must fly with."""


class SetpointTimeouts:
    def __init__(self, seconds: float, keep: bool = False, event: Callable[[str], None] | None = None) -> None:
        self.seconds = float(seconds)
        self.keep = keep
        self.event = event or (lambda text: None)
        self.params: dict[int, str] = {}  # sysid -> parameter name
        self.previous: dict[int, float] = {}  # sysid -> value read before anything was set
        self.confirmed: list[int] = []  # set to ``seconds`` and confirmed
        self.touched: list[int] = []  # a PARAM_SET was sent: restore these
        self.restored: list[int] = []
        self.not_restored: dict[int, str] = {}
        self.refused: str | None = None
        self.findings: dict[int, list[dict[str, Any]]] = {}  # --keep: sysid -> failed findings
        self._pending: asyncio.Task | None = None
        self._judged: dict[float, list[Any]] = {}  # value -> its failed findings (one judgement per value)
        # the loss action (loss_action_param), per sysid: its parameter, the value read first, touched / restored
        self.action_params: dict[int, tuple[str, int, str]] = {}
        self.action_previous: dict[int, int] = {}
        self.action_touched: list[int] = []
        self.action_restored: list[int] = []

    # -- before arming --------------------------------------------------------------------
    async def configure(self, vehicles: Sequence[VehicleState], adapters: Sequence[Autopilot],
                        scenario: Scenario) -> None:
        """Every vehicle set (or, with ``keep``, judged) and confirmed; SetpointTimeoutError otherwise."""
        results = await asyncio.gather(*[self._configure_one(v, a, scenario)
                                         for v, a in zip(vehicles, adapters, strict=True)], return_exceptions=True)
        errors = []
        for r in results:
            if isinstance(r, (ParamError, SetpointTimeoutError)):
                errors.append(str(r))
            elif isinstance(r, BaseException):
                raise r
        if errors:
            self.refused = "; ".join(errors)
            raise SetpointTimeoutError(self.refused)

    async def _configure_one(self, v: VehicleState, a: Autopilot, scenario: Scenario) -> None:
        name = self._param(v, a)
        prev = await a.get_param(v, name)
        self.previous[v.sysid] = prev
        if self.keep:
            failed = self._judge(scenario, prev)
            if failed:
                self.findings[v.sysid] = [{"name": getattr(f, "name", "?"), "detail": getattr(f, "detail", "")}
                                          for f in failed]
                raise SetpointTimeoutError(
                    f"vehicle {v.sysid}: its own {name} = {prev:g} s (--keep-setpoint-timeout) fails "
                    + "; ".join(f"check {getattr(f, 'name', '?')}: {getattr(f, 'detail', '')}" for f in failed))
            self.event(f"vehicle {v.sysid}: {name} = {prev:g} s kept (--keep-setpoint-timeout; checks pass)")
        else:
            self.touched.append(v.sysid)
            await a.set_param(v, name, self.seconds)
            self.confirmed.append(v.sysid)
            self.event(f"vehicle {v.sysid}: {name} {prev:g} -> {self.seconds:g} s (confirmed)")
        await self._configure_action(v, a)

    async def _configure_action(self, v: VehicleState, a: Autopilot) -> None:
        """The loss action set to stop-and-hold (and confirmed), or, with ``keep``, found so already."""
        if a.loss_action_param is None:
            return
        name, want, meaning = self.action_params[v.sysid] = a.loss_action_param
        prev = await a.get_int_param(v, name)
        self.action_previous[v.sysid] = prev
        if prev == want:
            self.event(f"vehicle {v.sysid}: {name} = {want} ({meaning}) already")
            return
        if self.keep:
            raise SetpointTimeoutError(
                f"vehicle {v.sysid}: its own {name} = {prev} (--keep-setpoint-timeout): a lost setpoint stream "
                f"would not make it stop and hold; set {name} = {want} ({meaning}) or let the ground station set it")
        self.action_touched.append(v.sysid)
        await a.set_int_param(v, name, want)
        self.event(f"vehicle {v.sysid}: {name} {prev} -> {want} ({meaning}, confirmed)")

    def _param(self, v: VehicleState, a: Autopilot) -> str:
        name = a.setpoint_timeout_param
        if name is None:
            raise SetpointTimeoutError(f"vehicle {v.sysid}: the {a.name} strategy has no setpoint timeout parameter")
        self.params[v.sysid] = name
        return name

    def _judge(self, scenario: Scenario, value: float) -> list[Finding]:
        """The findings of control.checks.physical_findings that fail for a setpoint timeout of ``value``."""
        if value in self._judged:
            return self._judged[value]
        from control import checks
        from scenario import check_spec

        try:
            failed = [f for f in checks.physical_findings(check_spec(scenario), setpoint_timeout_s=value) if not f.ok]
        except Exception as exc:  # noqa: BLE001 - a check that cannot run cannot pass
            raise SetpointTimeoutError(f"cannot judge a setpoint timeout of {value:g} s: "
                                       f"control.checks.physical_findings failed: {type(exc).__name__}: {exc}") from exc
        self._judged[value] = failed
        return failed

    # -- re-attach ------------------------------------------------------------------------
    def start_reattach(self, vehicles: Sequence[VehicleState], adapters: Sequence[Autopilot],
                       scenario: Scenario) -> None:
        """In the background while the re-attached fleet is held and landed (:meth:`restore` waits for it)."""
        self._pending = asyncio.create_task(self._reattach(vehicles, adapters, scenario), name="setpoint-timeout")

    async def _reattach(self, vehicles: Sequence[VehicleState], adapters: Sequence[Autopilot],
                        scenario: Scenario) -> None:
        results = await asyncio.gather(*[self._configure_one(v, a, scenario)
                                         for v, a in zip(vehicles, adapters, strict=True)], return_exceptions=True)
        for r in results:
            if isinstance(r, (ParamError, SetpointTimeoutError)):
                self.event(f"re-attach: warning: {r}")
            elif isinstance(r, BaseException) and not isinstance(r, asyncio.CancelledError):
                self.event(f"re-attach: warning: setpoint timeout: {type(r).__name__}: {r}")

    # -- after landing --------------------------------------------------------------------
    async def restore(self, vehicles: Sequence[VehicleState], adapters: Sequence[Autopilot]) -> None:
        """The remembered value back on every touched vehicle that is disarmed; failures are logged."""
        if self._pending is not None:
            try:
                await self._pending
            except asyncio.CancelledError:
                pass
            self._pending = None
        todo = [(v, a) for v, a in zip(vehicles, adapters, strict=True) if v.sysid in self.touched
                and v.sysid not in self.restored]
        await asyncio.gather(*[self._restore_one(v, a) for v, a in todo], return_exceptions=True)
        todo = [(v, a) for v, a in zip(vehicles, adapters, strict=True) if v.sysid in self.action_touched
                and v.sysid not in self.action_restored]
        await asyncio.gather(*[self._restore_action(v, a) for v, a in todo], return_exceptions=True)

    async def _restore_action(self, v: VehicleState, a: Autopilot) -> None:
        (name, want, meaning), prev = self.action_params[v.sysid], self.action_previous[v.sysid]
        if v.armed:
            self.event(f"vehicle {v.sysid}: {name} not restored to {prev}: still armed (keeps {want}, {meaning})")
            return
        try:
            await a.set_int_param(v, name, prev)
        except Exception as exc:  # noqa: BLE001 - a restore failure is logged, never fatal
            self.event(f"warning: vehicle {v.sysid}: {name} not restored to {prev}: {exc}")
            return
        self.action_restored.append(v.sysid)
        self.event(f"vehicle {v.sysid}: {name} {want} -> {prev} (restored, confirmed)")

    async def _restore_one(self, v: VehicleState, a: Autopilot) -> None:
        name, prev = self.params[v.sysid], self.previous[v.sysid]
        if v.armed:
            self.not_restored[v.sysid] = "still armed"
            self.event(f"vehicle {v.sysid}: {name} not restored to {prev:g} s: still armed (keeps {self.seconds:g} s)")
            return
        try:
            await a.set_param(v, name, prev)
        except Exception as exc:  # noqa: BLE001 - a restore failure is logged, never fatal
            self.not_restored[v.sysid] = str(exc)
            self.event(f"warning: vehicle {v.sysid}: {name} not restored to {prev:g} s: {exc}")
            return
        self.restored.append(v.sysid)
        self.not_restored.pop(v.sysid, None)
        self.event(f"vehicle {v.sysid}: {name} {self.seconds:g} -> {prev:g} s (restored, confirmed)")

    # -- summary.json ---------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        names = sorted(set(self.params.values()))
        return {
            "param": names[0] if len(names) == 1 else ({str(k): n for k, n in self.params.items()} or None),
            "kept": self.keep,
            "previous": {str(k): v for k, v in sorted(self.previous.items())},
            "set": None if self.keep else self.seconds,
            "confirmed": sorted(self.confirmed),
            "restored": sorted(self.restored),
            "not_restored": {str(k): v for k, v in sorted(self.not_restored.items())},
            "refused": self.refused,
            **({"failed_checks": {str(k): v for k, v in sorted(self.findings.items())}} if self.findings else {}),
            **({"loss_action": {
                "param": sorted({p[0] for p in self.action_params.values()}),
                "set": sorted({p[1] for p in self.action_params.values()}),
                "previous": {str(k): v for k, v in sorted(self.action_previous.items())},
                "touched": sorted(self.action_touched),
                "restored": sorted(self.action_restored),
            }} if self.action_params else {}),
        }
