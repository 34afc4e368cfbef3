"""What a robot's controller is told before it starts: Table 1 of the paper, plus the few values the paper
leaves to its Stage set-up, each with the reason for its default."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the sorting controller (Section 4.2, Table 1).

    Distances in metres, speeds in m/s, angles in radians, times in seconds.
    """

    # Where the line is and how y' is formed: y' = y - y0 + epsilon.
    y0: float = 0.0
    epsilon: float = 0.0
    # Drive: "unicycle" steers with Eq. 10-11; "holonomic" (the ideal profile) sets (vx, vy) directly.
    drive: str = "unicycle"
    # Table 1.
    max_speed: float = 1.2
    avoid_speed: float = 0.1
    avoid_turn_rate: float = 0.5
    avoid_distance: float = 1.0
    stop_distance: float = 0.5
    avoid_duration_min: float = 1.0
    avoid_duration_max: float = 2.0
    occlusion_speed: float = 0.2
    dispersal_duration: float = 1.5
    # Not in Table 1 (our documented picks).
    # Dispersal speeds are uniform in [-dispersal_speed, dispersal_speed]: 1.5 s at up to 0.6 m/s spreads the
    # line over about +-0.9 m, enough to open most lines of sight between 0.44 m long bodies 1 m apart.
    dispersal_speed: float = 0.6
    # Eq. 10 gain (1/s) and the turn-rate bound of a Pioneer 2-DX (its firmware allows about 100 deg/s).
    heading_gain: float = 2.0
    max_turn_rate: float = 1.7
    # Eq. 9 says y'_n = 0: the robot in the first place holds the line, returning to it at this rate (1/s).
    line_gain: float = 1.0
    # Laser readings count as "in front" within this half-angle of the heading.
    avoid_half_angle: float = math.radians(60.0)
    # Collision avoidance runs only for a robot that is trying to drive forward faster than this.
    avoid_min_speed: float = 0.02
    collision_avoidance: bool = True

    def validate(self) -> list[str]:
        """Every problem with these values, as messages naming the field (empty when all is well)."""
        problems = []
        for name, value in vars(self).items():
            if isinstance(value, bool) or name == "drive":
                continue
            if not isinstance(value, int | float) or math.isnan(value):
                problems.append(f"controller.{name} must be a number, got {value!r}")
            elif name not in ("y0", "epsilon") and value < 0:
                problems.append(f"controller.{name} must be >= 0, got {value!r}")
            elif name not in ("max_speed",) and math.isinf(value):
                problems.append(f"controller.{name} must be finite, got {value!r}")
        if self.drive not in ("unicycle", "holonomic"):
            problems.append(f"controller.drive must be 'unicycle' or 'holonomic', got {self.drive!r}")
        if self.avoid_duration_max < self.avoid_duration_min:
            problems.append("controller.avoid_duration_max must be >= controller.avoid_duration_min")
        if self.stop_distance > self.avoid_distance:
            problems.append("controller.stop_distance must be <= controller.avoid_distance")
        return problems
