"""The control loop's clock: ticks at ``rate_hz`` paced by the vehicles' clock (time_boot_ms).

The reference is the leader's clock as the ground station estimates it (:class:`VehicleClock`:
rate and offset fitted to its time_boot_ms stamps). A simulator at ``--speedup K`` runs that clock
K times faster, so the loop ticks K times faster in wall time and the flight is the same. The tick
times are exact multiples of 1/rate_hz in vehicle time; a tick that comes too late (the ground
station could not keep up) is skipped and counted, and the next step gets the longer dt; how late
the last tick came (``late_s``) and how many ticks in a row skipped (``late_run``) are the mission's
timing watchdog.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import numpy as np

from gcs.vehicle import VehicleClock


class Pacer:
    def __init__(self, clock: VehicleClock, rate_hz: float, late_tolerance_s: float = 0.0) -> None:
        if not 0 < rate_hz <= 1000:
            raise ValueError(f"rate_hz must be in (0, 1000], got {rate_hz}")
        self.clock = clock
        # lockstep: the simulator waits for us, so a tick late by less than this is flown, not skipped
        # (the lateness is the clock's quantization by telemetry, bounded by the simulator's lead)
        self.late_tolerance_s = late_tolerance_s
        self.dt_s = 1.0 / rate_hz
        self._k: int | None = None
        self.ticks = 0
        self.skipped = 0
        self.late_s = 0.0  # how late (vehicle s) the last tick came after its planned time
        self.late_run = 0  # ticks in a row that skipped one or more planned ticks

    def now_s(self) -> float:
        return self.clock.now_s()

    async def sleep_until(self, t_s: float) -> float:
        """Sleep until the vehicle clock reads ``t_s``; returns the reading."""
        while True:
            now = self.clock.now_s()
            if now >= t_s:
                return now
            await asyncio.sleep(min((t_s - now) / max(self.clock.rate, 1e-3), 0.05))

    async def next_tick(self) -> tuple[float, float]:
        """Wait for the next tick; returns (tick time in vehicle seconds, dt since the previous tick)."""
        if self._k is None:
            self._k = math.ceil(self.clock.now_s() / self.dt_s)
            prev = self._k - 1
        else:
            prev = self._k
            self._k += 1
        now = await self.sleep_until(self._k * self.dt_s)
        self.late_s = now - self._k * self.dt_s
        late = int(self.late_s / self.dt_s) if self.late_s > self.late_tolerance_s else 0
        if late > 0:
            self.skipped += late
            self._k += late
            self.late_run += 1
        else:
            self.late_run = 0
        self.ticks += 1
        return self._k * self.dt_s, (self._k - prev) * self.dt_s


def saturate(v: np.ndarray, limit: float) -> np.ndarray:
    """Row-wise speed limit of (n, 3) velocities."""
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(speed, 1e-12))


def separate(targets: np.ndarray, min_distance_m: float, movable: np.ndarray, iterations: int = 50,
             horizontal: bool = False) -> np.ndarray:
    """Hold targets pushed apart until every pair is at least ``min_distance_m`` apart (a pair with a
    vehicle that cannot be moved: only the other one moves); (n, 3) in, (n, 3) out, horizontal pushes
    only (a faulty vehicle falls: the space below it is not a way out). ``horizontal``: the distance is
    measured horizontally too: targets the vehicles will come down from vertically (two vehicles stacked
    2 m apart in height collide when both land)."""
    out = np.array(targets, dtype=float)
    mov = np.asarray(movable, dtype=bool)
    a, b = np.triu_indices(len(out), 1)
    for _ in range(iterations):
        d = out[a] - out[b]
        dist = np.linalg.norm(d[:, :2] if horizontal else d, axis=1)
        close = (dist < min_distance_m) & (mov[a] | mov[b])
        if not close.any():
            break
        dxy = d[:, :2]
        nxy = np.linalg.norm(dxy, axis=1, keepdims=True)
        dirs = np.where(nxy > 1e-9, dxy / np.maximum(nxy, 1e-12), np.array([1.0, 0.0]))
        need = (min_distance_m - dist + 1e-3)[:, None] * dirs * close[:, None]
        share_a = np.where(mov[b], 0.5, 1.0) * mov[a]
        share_b = np.where(mov[a], 0.5, 1.0) * mov[b]
        push = np.zeros_like(out[:, :2])
        np.add.at(push, a, need * share_a[:, None])
        np.add.at(push, b, -need * share_b[:, None])
        out[:, :2] += push
    return out


def goto_velocity(positions: np.ndarray, targets: np.ndarray, gain_per_s: float, max_speed_m_s: float
                  ) -> np.ndarray:
    """Proportional approach to fixed positions (hover positions, hold points), speed-limited."""
    return saturate(gain_per_s * (np.asarray(targets) - np.asarray(positions)), max_speed_m_s)


TickFn = Callable[[float, float], None]
