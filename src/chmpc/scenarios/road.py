"""Road geometry of the three scenarios of Section V, as frozen dataclasses.

The same objects define the safe sets (Eqs. safety_overtake and safety_merge use the lane
width and the merge section) and the pictures (lane centres, markings, extents). Lengths are
in metres; x points along the highway, y to its left.
"""

from __future__ import annotations

from dataclasses import dataclass

from chmpc.core.validation import is_finite_number, require

#: The paper's car length l_car [m] (Section V).
CAR_LENGTH = 5.0
#: The paper's lane width w_lane [m] (Eq. safety_overtake).
LANE_WIDTH = 3.6






@dataclass(frozen=True)
class Highway:
    """A straight two-lane highway along x, lanes indexed 0 (right) and 1 (left).

    Lane i is centred at y = (i + 1/2) * lane_width, so with 3.6 m lanes the right lane is
    at y = 1.8 and the left (passing) lane at y = 5.4, as in the paper (Eq. safety_merge
    writes them w_lane / 2 and 3 w_lane / 2). The road spans x_min <= x <= x_max; a car past
    x_max has left the modelled road.
    """

    lane_width: float
    x_min: float
    x_max: float

    def __post_init__(self) -> None:
        require(is_finite_number(self.lane_width) and self.lane_width > 0.0, "lane_width",
                 f"must be a positive number, got {self.lane_width!r}")
        require(is_finite_number(self.x_min) and is_finite_number(self.x_max) and self.x_min < self.x_max,
                 "x_max", f"must exceed x_min, got x_min={self.x_min!r}, x_max={self.x_max!r}")

    @property
    def lane_centres(self) -> tuple[float, float]:
        """(y of the right lane's centre, y of the left lane's centre)."""
        return (0.5 * self.lane_width, 1.5 * self.lane_width)

    @property
    def right_lane_y(self) -> float:
        return self.lane_centres[0]

    @property
    def left_lane_y(self) -> float:
        return self.lane_centres[1]

    @property
    def markings_y(self) -> tuple[float, float, float]:
        """y of the right edge, the centre marking and the left edge."""
        return (0.0, self.lane_width, 2.0 * self.lane_width)


@dataclass(frozen=True)
class MergeSection:
    """The section 20 < x <= 100 of Eq. safety_merge where the ego may (and must) merge.

    Before x_start the ego must be in the right lane, after x_end in the left lane; the right
    lane ends at x_end (drawn dashed between x_start and x_end, as in the paper's Fig. 3).
    """

    x_start: float
    x_end: float

    def __post_init__(self) -> None:
        require(is_finite_number(self.x_start) and is_finite_number(self.x_end) and self.x_start < self.x_end,
                 "x_end", f"must exceed x_start, got x_start={self.x_start!r}, x_end={self.x_end!r}")

    def contains(self, x: float) -> bool:
        """x_start < x <= x_end."""
        return self.x_start < x <= self.x_end


@dataclass(frozen=True)
class MergingRoad:
    """The highway with its merge section (right lane ends at section.x_end)."""

    highway: Highway
    section: MergeSection

    def __post_init__(self) -> None:
        require(self.highway.x_min <= self.section.x_start and self.section.x_end <= self.highway.x_max,
                 "section", "must lie within the highway's x extent")


@dataclass(frozen=True)
class Intersection:
    """Two two-lane roads crossing at right angles, with right-hand traffic.

    The ego drives east (+x) along the line y = 0, the centre of its lane; the human drives
    north (+y) along x = 0. Their paths cross at the conflict point (0, 0), so a car's
    position along its road is its signed distance past that point (negative before it).
    With right-hand traffic each car keeps half a lane to the right of its road's centre
    line, so the centre of the crossing is at (-lane_width / 2, +lane_width / 2): the
    east-west road spans y in [centre_y - lane_width, centre_y + lane_width], the north-south
    road x in [centre_x - lane_width, centre_x + lane_width]. Roads are drawn up to
    ``approach`` metres from the centre each way.
    """

    lane_width: float
    approach: float

    def __post_init__(self) -> None:
        require(is_finite_number(self.lane_width) and self.lane_width > 0.0, "lane_width",
                 f"must be a positive number, got {self.lane_width!r}")
        require(is_finite_number(self.approach) and self.approach > 2.0 * self.lane_width, "approach",
                 f"must exceed the road width {2.0 * self.lane_width}, got {self.approach!r}")

    @property
    def conflict_point(self) -> tuple[float, float]:
        return (0.0, 0.0)

    @property
    def centre(self) -> tuple[float, float]:
        """Centre of the crossing (where the two roads' centre lines meet)."""
        return (-0.5 * self.lane_width, 0.5 * self.lane_width)

    @property
    def ego_heading(self) -> tuple[float, float]:
        """Unit direction of the ego's road (east)."""
        return (1.0, 0.0)

    @property
    def human_heading(self) -> tuple[float, float]:
        """Unit direction of the human's road (north)."""
        return (0.0, 1.0)

    @property
    def ego_lane_y(self) -> float:
        return 0.0

    @property
    def human_lane_x(self) -> float:
        return 0.0

    @property
    def road_half_width(self) -> float:
        return self.lane_width
