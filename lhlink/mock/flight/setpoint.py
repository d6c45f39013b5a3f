"""The firmware's ``setpoint_t``: per axis a mode and the values the controller follows."""
from __future__ import annotations

from dataclasses import dataclass, field

DISABLE, ABS, VELOCITY = 0, 1, 2
"""``stab_mode_t``: modeDisable, modeAbs, modeVelocity."""


@dataclass
class Setpoint:
    """All zero (every mode disabled, no thrust) is the null setpoint: motors off."""

    mode: dict = field(default_factory=lambda: dict.fromkeys(
        ("x", "y", "z", "roll", "pitch", "yaw", "quat"), DISABLE))
    position: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m, world
    velocity: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m/s, world
    acceleration: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m/s^2
    attitude: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # roll, pitch, yaw deg
    attitude_rate: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # deg/s
    thrust: float = 0.0  # PWM units, 0..65535
    velocity_body: bool = False
    timestamp_s: float = 0.0

    def copy(self) -> "Setpoint":
        return Setpoint(dict(self.mode), list(self.position), list(self.velocity),
                        list(self.acceleration), list(self.attitude), list(self.attitude_rate),
                        self.thrust, self.velocity_body, self.timestamp_s)

    @property
    def is_null(self) -> bool:
        return all(m == DISABLE for m in self.mode.values()) and self.thrust == 0
