"""The ladder's memory: what a robot keeps between observations, its phases, and the status it reports."""

from __future__ import annotations

from msgspec import Struct

from fallin.agents.controllers.ladder_plan import UP

LINE, SETTLE, REST, SWAP, LEVEL = ("line", "settle", "rest", "swap", "level")


class Memory(Struct, frozen=True):
    """What a robot keeps between observations: x (odometry, from the start), its slot's `index` and the team's
    size `n` once the waves have passed."""

    robot: int
    t: float | None = None
    dt: float = 0.0
    heading: float = UP
    linear: float = 0.0
    x: float = 0.0
    line_y: float = 0.0
    spacing: float = 0.0
    left_face: float | None = None  # where the left and right neighbours' near faces were at the start (m)
    right_face: float | None = None
    index: int | None = None
    from_right: int | None = None
    n: int | None = None
    phase: str = LINE
    phase_ticks: int = 0
    slot: float = 0.0  # the x of the slot it owns or is moving to
    target_y: float = 0.0
    side: int = 0  # the direction of the swap under way: +1 right, -1 left
    facing: int = 1  # +1 up, -1 down: each swap turns a robot half round
    decided: int = -1  # the last swap instant the robot has decided at
    left_id: int | None = None  # the robots seen resting in the columns to the left and right since the last
    right_id: int | None = None  # instant (by their fiducials)
    doubts: int = 0  # swap instants passed over because the partner was not seen
    partner: int | None = None  # the swap's partner, where its fiducial was seen CHECK_TICKS[0] into the swap,
    partner_at: tuple[float, float] | None = None  # and whether it has since been seen swapping too
    partner_moved: bool = False
    aborts: int = 0  # swaps turned back because the partner was not swapping
    wheels: tuple[float, float] | None = None  # the wheel odometry's last (x, y), on a base that reports it
    y_bias: float = 0.0  # how far the observed y and heading are off the line the neighbours rest on, as the
    heading_bias: float = 0.0  # fiducials of the resting robots either side show it (`_levelled`)
    problem: str = ""

    @property
    def turn(self) -> int:
        """The half circle of the swap under way, decided at instant `decided`: -1 clockwise at an even instant (the
        right-mover over the top), +1 counter-clockwise at an odd one."""
        return -1 if self.decided % 2 == 0 else 1

    @property
    def state(self) -> str:
        """The phase, or the kind of problem that stopped the robot (the part of its text before any colon, which
        fits the wire's label)."""
        return self.problem.partition(":")[0] if self.problem else self.phase
