"""What the passage phase machine asks for and reports: its phases, the actions and velocity setpoints it
decides on, its tuning beyond the paper's numbers, and the per-tick record for the flight log.

Values only (frozen dataclasses, SI units); :mod:`companion.control.passage` decides, the mission loop
(:mod:`companion.mission`) carries the actions out on a :class:`vehicles.Vehicle`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from vehicles.base import BodyVelocity

class Phase(str, enum.Enum):
    TAKEOFF = "TAKEOFF"
    SEARCH = "SEARCH"
    ALIGN = "ALIGN"
    ENTER = "ENTER"
    TURN = "TURN"
    ALIGN_EXIT = "ALIGN_EXIT"
    EXIT = "EXIT"
    RETRACE = "RETRACE"
    LAND = "LAND"
    HOLD = "HOLD"


#: Phases in which the vehicle is (or may be) inside the box: a failure there lands.
INSIDE = frozenset({Phase.ENTER, Phase.TURN, Phase.ALIGN_EXIT, Phase.EXIT, Phase.RETRACE})


# -- what the controller asks for ------------------------------------------------------------------
@dataclass(frozen=True)
class Velocity:
    """Stream this body-velocity setpoint now."""

    command: BodyVelocity


@dataclass(frozen=True)
class Takeoff:
    height_m: float | None = None


@dataclass(frozen=True)
class Move:
    """Odometry move in the current level frame (forward, right, down), metres."""

    forward_m: float
    right_m: float
    down_m: float
    speed_m_s: float


@dataclass(frozen=True)
class Land:
    pass


@dataclass(frozen=True)
class Hold:
    pass


Action = Takeoff | Move | Land | Hold
Decision = Velocity | Action


@dataclass(frozen=True)
class ControllerSettings:
    """Tuning of the phase machine beyond the paper's thresholds and gains (SI units)."""

    depth_gain_per_s: float = 1.5
    min_approach_m_s: float = 0.05
    slow_when_off_by_m: float = 0.5
    search_hold_s: float = 0.5
    search_yaw_rate_rad_s: float = math.radians(30.0)
    search_vertical_m_s: float = 0.2
    search_dwell_s: float = 0.3
    #: the search holds the horizontal position where it began (odometry) to within the slack: P gain on
    #: the distance past it, speed cap per axis
    search_station_gain_per_s: float = 0.8
    search_station_max_m_s: float = 0.15
    search_station_slack_m: float = 0.15
    floor_margin_m: float = 0.3
    search_below_start_m: float = 0.3
    #: the search plan's own lowest height below the start (its height steps and the pattern that flies
    #: them; the moves outside keep ``search_below_start_m``): 0.6 m, so that the plan's -0.6 m step is
    #: flown (within 0.3 m it was clamped onto -0.3 m, and hard-7-81, 1.12 m above its entrance and 1.9 m
    #: from it, has the entrance below the view at any yaw until 0.6 m lower)
    search_plan_below_start_m: float = 0.6
    search_above_start_m: float = 0.8
    lost_back_off_after_s: float = 1.5
    back_off_m: float = 0.4
    back_off_behind_start_m: float = 0.5
    max_reacquire: int = 8
    close_in_beyond_m: float = 2.0
    close_in_min_sightings: int = 2
    close_in_step_m: float = 0.5
    close_in_stop_m: float = 2.1
    close_in_budget_m: float = 1.5
    close_in_speed_m_s: float = 0.3
    lost_edge_fraction: float = 0.3
    enter_speed_m_s: float = 0.5
    enter_move_speed_m_s: float = 0.5
    through_band_m_s: float = 0.2
    enter_blind_depth_m: float = 0.65
    enter_stop_off_m: float = 0.04
    exit_clearance_m: float = 0.5
    exit_speed_m_s: float = 0.8
    turn_rate_rad_s: float = math.radians(90.0)
    #: the half turn's hold on its point (P, 1/s; at most twice ``inside_hold_max_m_s``): the box's
    #: turbulence slid a vehicle 11 cm toward a side wall in a turn held at 1 /s (rig-24-7)
    turn_hold_gain_per_s: float = 1.5
    orbit_feedforward: float = 1.0
    gain_boost: float = 2.0
    min_integral_ratio_per_s: float = 0.3
    inside_search_after_s: float = 1.5
    inside_search_yaw_rad: float = math.radians(20.0)
    exit_heading_tol_rad: float = math.radians(5.0)
    inside_hold_gain_per_s: float = 1.0
    inside_hold_max_m_s: float = 0.15
    recentre_off_m: float = 0.03
    #: the blind move into the box flies along the heading when the trapezoid says the vehicle faces the
    #: entrance squarely to within this (else along the bearing ALIGN set off on)
    squared_up_rad: float = math.radians(8.0)
    retrace_square_up_rad: float = math.radians(3.0)
    odometry_drift_m_s: float = 0.004
    entrance_fix_sightings: int = 15
    entrance_gate_m: float = 0.3
    odometry_yaw_error: float = 0.02
    commit_confirmed_only: bool = True
    align_patience_s: float = 20.0
    align_relax_s: float = 20.0
    align_relax_max: float = 2.0
    #: ALIGN_EXIT's cap of the relaxed limits (see :func:`companion.control.estimate.relaxed`): inside the box,
    #: where not aligning means the phase's 45 s and a retrace by odometry
    exit_relax_max: float = 3.0
    range_fix_inside: bool = True
    range_fix_wall_margin_m: float = 0.08
    range_fix_max_m: float = 0.3
    range_fix_gain: float = 0.3
    range_fix_error_m: float = 0.01


@dataclass(frozen=True)
class Outcome:
    success: bool
    reason: str
    exit_by: str | None = None


@dataclass(frozen=True)
class TickInfo:
    """What the controller computed in one step, for the flight log."""

    phase: Phase
    y_error_m: float | None = None
    z_error_m: float | None = None
    yaw_error_px: float | None = None
    depth_m: float | None = None
    aligned: bool = False
    lost_s: float = 0.0
