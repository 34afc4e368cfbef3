"""What a robot of the exchange controller remembers (agents/controllers/exchange.py decides with it,
exchange_motion.py moves by it): its phases, what it has seen of each neighbour, and its Memory."""

from __future__ import annotations

from msgspec import Struct

from fallin.agents.controllers.paper import role_of

REST, CLIMB, TRAVEL, WAIT, DESCEND = "rest", "climb", "travel", "wait", "descend"

# One sighting of a neighbour: (t, its x in my odometry frame, range, its y, my own y).
Reading = tuple[float, float, float, float, float]


class View(Struct, frozen=True):
    """What a robot has seen of one neighbour since it came into sight: recent readings (the neighbour's x
    in my odometry frame, range, and its y), whether it was last seen still and in order, and where it was
    last seen before it was hidden."""

    since: float | None = None
    readings: tuple[Reading, ...] = ()  # oldest first
    settled: bool = False
    hidden_since: float | None = None
    last: tuple[Reading, ...] = ()  # the last readings before it was hidden


class Memory(Struct, frozen=True):
    """What a robot keeps between observations (a frozen struct, as the paper controller's: see its Memory)."""

    robot: int
    seed: int
    draws: int = 0
    t: float | None = None
    heading: float = 0.0
    linear: float = 0.0
    lateral: float = 0.0
    x: float = 0.0  # odometry: x relative to the start
    slot: float = 0.0  # in the odometry frame
    old_slot: float = 0.0
    column: float = 0.0  # the x a robot changing height holds
    rest_y: float | None = None
    height_since: float = 0.0  # when rest_y was last chosen
    phase: str = REST
    partner: int = 0
    lane_y: float = 0.0
    lead: float = 0.0  # how far short of the new column (signed along the way) it waits for the partner
    undone: bool = False  # on its way back to the slot it gave up: no partner to wait for
    phase_since: float = 0.0
    lower: View = View()
    upper: View = View()
    seen_lower: bool = False
    seen_upper: bool = False
    upper_exists: bool = False

    @property
    def role(self) -> str:
        return role_of(self.seen_lower, self.seen_upper)

    @property
    def state(self) -> str:
        return self.phase
