"""What a robot's controller is told before it starts: Table 1 of the paper, plus the few values the paper
leaves to its Stage set-up, each with the reason for its default."""

from __future__ import annotations

import math
from dataclasses import dataclass

from fallin.agents import settings
from fallin.agents.settings import setting


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the sorting controller (Section 4.2, Table 1).

    Distances in metres, speeds in m/s, angles in radians, times in seconds. Every instance is valid: one with
    a bad value raises ValueError naming every bad field.
    """

    # Which controller runs on the robots: a name of fallin.agents.controllers.registry.CONTROLLERS
    # ("paper": Section 4.2).
    name: str = setting("paper")
    # Where the line is and how y' is formed: y' = y - y0 + epsilon.
    y0: float = setting(0.0)
    epsilon: float = setting(0.0)
    # Drive: "unicycle" steers with Eq. 10-11; "holonomic" (the ideal profile) sets (vx, vy) directly. The one
    # setting of the drive: the world drives the bodies by it too.
    drive: str = setting("unicycle", choices=("unicycle", "holonomic"))
    # Table 1.
    max_speed: float = setting(1.2, low=0, open_low=True, infinite=True)
    avoid_speed: float = setting(0.1, low=0, open_low=True)
    avoid_turn_rate: float = setting(0.5, low=0, open_low=True)
    avoid_distance: float = setting(1.0, low=0)
    stop_distance: float = setting(0.5, low=0)
    avoid_duration_min: float = setting(1.0, low=0)
    avoid_duration_max: float = setting(2.0, low=0)
    occlusion_speed: float = setting(0.2, low=0, open_low=True)
    dispersal_duration: float = setting(1.5, low=0)
    # Not in Table 1 (our documented picks).
    # Dispersal speeds are uniform in [-dispersal_speed, dispersal_speed]: 1.5 s at up to 0.6 m/s spreads the
    # line over about +-0.9 m, enough to open most lines of sight between 0.44 m long bodies 1 m apart.
    dispersal_speed: float = setting(0.6, low=0)
    # Eq. 10 gain (1/s) and the turn-rate bound of a Pioneer 2-DX (its firmware allows about 100 deg/s).
    heading_gain: float = setting(2.0, low=0, open_low=True)
    max_turn_rate: float = setting(1.7, low=0, open_low=True)
    # Eq. 9 says y'_n = 0: the robot in the first place holds the line, returning to it at this rate (1/s).
    line_gain: float = setting(1.0, low=0)
    # Eq. 10 turns the heading toward v; with reverse the robot turns its axis toward v or -v, whichever is
    # nearer, and backs along it (Eq. 11's cos is then negative). Sensor noise flips the sign of small
    # desired velocities from tick to tick: without reverse each flip starts a half turn at full rate, and
    # the sum of those part-turns walks a robot steadily away from its resting place.
    reverse: bool = setting(True)
    # Laser readings count as "in front" within this half-angle of the heading.
    avoid_half_angle: float = setting(math.radians(60.0), low=0, high=math.pi)
    # Collision avoidance runs only for a robot trying to drive forward faster than this: one slower than the
    # avoidance speed itself (a robot settling next to a neighbour) gains nothing from a manoeuvre.
    avoid_min_speed: float = setting(0.1, low=0)
    collision_avoidance: bool = setting(True)
    # A robot's id is its rank, so robot r > 1 knows r - 1 exists, and one that has seen any id above r knows
    # r + 1 exists: it counts them as needed before it has seen them. Without this two sorted halves of the
    # team that never saw each other across the line are a stable, unsorted equilibrium.
    infer_neighbours: bool = setting(True)
    # While a needed neighbour is hidden the robot creeps at occlusion_speed in its last direction (the
    # paper), reversing it after every occlusion_sweep seconds of unbroken occlusion (0: never). A creep that
    # never turns takes a robot out of fiducial range for good, and with it the one that needs it.
    occlusion_sweep: float = setting(10.0, low=0)
    # The world holds each command for a whole tick, which makes Eq. 5-9 a forward Euler scheme; Euler
    # amplifies the flow's oscillating modes and drifts the spectrum by O(tick). With "abK" the robot sends the
    # K-th order Adams-Bashforth combination of its own last K desired velocities (ab2: 1.5 v_k - 0.5 v_(k-1)):
    # still local, and it keeps the ideal profile's final positions on the initial set (docs/model.md).
    integration: str = setting("euler", choices=("euler", "ab2", "ab3", "ab4"))
    # The flow runs at gain min(1, flow_gain_min + flow_gain_rate t) (fallin.agents.controllers.multistep.flow_gain): a
    # gain common to all robots only retimes the flow. The ideal profile ramps it (rate 0.005/s) from a start that the
    # scenario sets from its start positions where flow_gain_min is not given (fallin.world.scenario._with_flow_gain).
    flow_gain_min: float = setting(1.0, low=0, high=1, open_low=True)
    flow_gain_rate: float = setting(0.0, low=0)
    # The fiducial finder's specified noise (uniform, +-), which the robot knows from its data sheet; the
    # scenario copies it from the sensor parameters. Used only to unbias squared offsets (see controller).
    fiducial_range_noise: float = setting(0.0, low=0)
    fiducial_bearing_noise: float = setting(0.0, low=0)
    unbiased_squares: bool = setting(True)
    # The world's tick (s) and the body's footprint (m), which the scenario copies from [world] and [body] (as it
    # copies max_speed and max_turn_rate down to the body's bounds): a controller that plans motions in ticks,
    # or keeps its body clear of another's, takes them from here rather than from the Pioneer's constants.
    # (The world's own sections bound them: world.tick <= 10 s, body sizes <= 100 m.)
    tick: float = setting(0.1, low=0, open_low=True, high=10.0)
    body_length: float = setting(0.44, low=0, open_low=True, high=100.0)
    body_width: float = setting(0.38, low=0, open_low=True, high=100.0)

    def __post_init__(self) -> None:
        problems = self.validate()
        if problems:
            raise ValueError("; ".join(problems))

    def validate(self) -> list[str]:
        """Every problem with these values, as messages naming the field (empty when all is well): each field's
        declared range (agents/settings.py), then the bounds between fields."""
        problems = settings.problems("controller", self)
        if self.name == "":
            # Which names exist is the registry's to say (fallin.agents.controllers.registry.get), not the parameters'.
            problems.append(f"controller.name must be a controller's name, got {self.name!r}")
        if problems:
            return problems
        if self.avoid_duration_max < self.avoid_duration_min:
            problems.append("controller.avoid_duration_max must be >= controller.avoid_duration_min")
        if self.stop_distance > self.avoid_distance:
            problems.append("controller.stop_distance must be <= controller.avoid_distance")
        return problems
