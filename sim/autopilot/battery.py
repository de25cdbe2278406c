"""The battery model: charge drawn by the motors, and the readings SYS_STATUS / BATTERY_STATUS send.

Contract: :class:`Battery` knows nothing of the link or the flight; the autopilot owns one, calls
:meth:`Battery.drain` every tick while armed and :meth:`Battery.reading` when it encodes telemetry.
The current model is a function of the motors' mean speed alone (:func:`motor_current_a`).
"""

from __future__ import annotations

BATTERY_CAPACITY_MAH = 5000.0
BATTERY_CELLS = 4
IDLE_CURRENT_A = 0.3  # what a disarmed vehicle draws (avionics only)
HOVER_MOTOR_RAD_S = 485.0


def motor_current_a(motor_mean_rad_s: float) -> float:
    """Current draw at a mean motor speed (0.5 A avionics + about 14 A per motor-hover equivalent)."""
    ratio = motor_mean_rad_s / HOVER_MOTOR_RAD_S
    return 0.5 + 14.0 * ratio * ratio


class Battery:
    """A ``BATTERY_CELLS`` LiPo of ``BATTERY_CAPACITY_MAH`` with a linear voltage curve."""

    __slots__ = ("energy_mah",)

    def __init__(self) -> None:
        self.energy_mah = 0.0  # charge drawn so far

    def drain(self, current_a: float, dt_s: float) -> None:
        self.energy_mah += current_a * dt_s / 3.6

    def reading(self, current_a: float) -> tuple[float, float, int]:
        """(voltage V, current A, remaining %) while drawing ``current_a``."""
        frac = max(0.0, 1.0 - self.energy_mah / BATTERY_CAPACITY_MAH)
        volt = BATTERY_CELLS * (3.5 + 0.7 * frac) - 0.01 * current_a
        return volt, current_a, int(round(100 * frac))
