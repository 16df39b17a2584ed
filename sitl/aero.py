"""Proximity aerodynamics of a small quad near the floor, the ceiling and walls (each with a switch).

Formulas and magnitudes (R = prop radius, 3.8 cm for the Tello's 3-inch props; research notes
``vision_sim.md`` section 4):

**Ground effect** (Cheeseman & Bennett 1955, single rotor at constant power), h = prop-disc height above
the surface below::

    T_IGE / T_OGE = 1 / (1 - (R / 4h)^2)

+29 % at 2 cm, +11 % at 3 cm, **+3.8 % at 5 cm**, +1.6 % at 7.5 cm, +0.9 % at 10 cm, +0.2 % at 20 cm.  It is
singular at h = R/4; h is clamped at R/2 (ratio 1.333).  "Below" is whatever surface is under the vehicle:
the floor, the box's inner floor, the box lid or the stand.

**Ceiling effect** (momentum-theory form used in a Crazyflie firmware fork, after Hsiao & Chirarattananon
2019), h = prop-disc distance to the surface above::

    T_c / T_inf = 0.5 + 0.5 sqrt(1 + R^2 / (8 h^2)),  clamped at 1.37 (h < R/4)

+10 % at 2 cm, +4.8 % at 3 cm, **+1.8 % at 5 cm**, +0.5 % at 10 cm.  Extra thrust near a ceiling pulls the
vehicle up toward it ("sticks to the ceiling"), as inside the box under its lid.

**Wall (sidewall) effect**: a suction force toward each wall, horizontal, along the wall normal, with
d = distance from the nearest rotor centre to the wall::

    F = k T ((1.5R / d)^n - (1.5R / d_c)^n) / (1 - (1.5R / d_c)^n)   for d < d_c,  else 0

with k = ``wall_force_ratio`` = 2 % of the thrust at d = 1.5 R (5.7 cm), n = 3, d_c = 3 R (11.4 cm): 0.7 %
at 2 R, 0 beyond 3 R; when the guards touch the wall (d = 8.5 - 4.2 = 4.3 cm = 1.13 R) it is 5.0 % of T
(d is clamped at R/2, unreachable with guards).  Plus the **vertex effect** (two walls and the floor,
Aeronautical Journal 2025): the thrust falls to ``vertex_thrust_ratio`` = 93 % at rotor height 2.5 R with
both walls at 1.5 R; we scale the loss by s(d1) s(d2) s_g(h), each s = 1 inside (1.5 R walls, 2.5 R floor)
falling linearly to 0 at 3 R (walls) / 5 R (floor).

**Box turbulence** (recirculation inside a closed box): a random horizontal/vertical force, an
Ornstein-Uhlenbeck process with std ``turbulence_force_ratio`` x weight (1 % by default) and correlation time
0.3 s, active while the vehicle centre is inside the box; with the position hold it makes a hovering vehicle
wander by 1-3 cm.

Distances come from MuJoCo rays cast from the prop-plane centre against the collision geometry (box walls,
stand and room): down, up and the four horizontal directions along the box's axes.  The horizontal distance
of the nearest rotor is the ray length minus the largest projection of a rotor centre on the ray direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "AeroEffects",
    "ceiling_effect_ratio",
    "ground_effect_ratio",
    "vertex_thrust_ratio",
    "wall_force_ratio",
]

#: Prop heights are clamped at this many prop radii for the ground effect (the formula's pole is at 0.25).
GROUND_CLAMP_RADII = 0.5
#: Ceiling ratio clamp (reached at h = R / 4).
CEILING_RATIO_MAX = 1.37
#: Distances are clamped at this many prop radii for the wall force.
WALL_CLAMP_RADII = 0.5


def ground_effect_ratio(height_m: float, prop_radius_m: float) -> float:
    """Cheeseman-Bennett T_IGE / T_OGE at prop-disc height ``height_m`` above a surface (>= 1)."""
    if not math.isfinite(height_m):
        return 1.0
    h = max(height_m, GROUND_CLAMP_RADII * prop_radius_m)
    q = prop_radius_m / (4.0 * h)
    return 1.0 / (1.0 - q * q)


def ceiling_effect_ratio(distance_m: float, prop_radius_m: float) -> float:
    """Thrust ratio at prop-disc distance ``distance_m`` below a ceiling (>= 1, clamped at 1.37)."""
    if not math.isfinite(distance_m):
        return 1.0
    if distance_m < 0.25 * prop_radius_m:
        return CEILING_RATIO_MAX
    r = 0.5 + 0.5 * math.sqrt(1.0 + prop_radius_m ** 2 / (8.0 * distance_m ** 2))
    return min(r, CEILING_RATIO_MAX)


def wall_force_ratio(distance_m: float, prop_radius_m: float, ratio_at_1p5r: float = 0.02,
                     exponent: float = 3.0, cutoff_radii: float = 3.0) -> float:
    """Suction toward a wall as a fraction of the thrust, at rotor-centre-to-wall distance ``distance_m``."""
    if not math.isfinite(distance_m):
        return 0.0
    dc = cutoff_radii * prop_radius_m
    if distance_m >= dc:
        return 0.0
    d = max(distance_m, WALL_CLAMP_RADII * prop_radius_m)
    ref = 1.5 * prop_radius_m
    tail = (ref / dc) ** exponent
    return ratio_at_1p5r * ((ref / d) ** exponent - tail) / (1.0 - tail)


def _ramp(x: float, full: float, zero: float) -> float:
    if x <= full:
        return 1.0
    if x >= zero:
        return 0.0
    return (zero - x) / (zero - full)


def vertex_thrust_ratio(wall1_m: float, wall2_m: float, floor_m: float, prop_radius_m: float,
                        ratio: float = 0.93) -> float:
    """Thrust ratio in a vertex region (two perpendicular walls and the floor); 1 away from it."""
    r = prop_radius_m
    s = (_ramp(wall1_m, 1.5 * r, 3.0 * r) * _ramp(wall2_m, 1.5 * r, 3.0 * r) * _ramp(floor_m, 2.5 * r, 5.0 * r))
    return 1.0 - (1.0 - ratio) * s


@dataclass
class AeroEffects:
    """The proximity effects at one instant (what :class:`sitl.world.World` applies and logs).

    ``thrust_ratio`` multiplies the commanded thrust; ``wall_force_ned_n`` is the total suction force;
    the distances are what the effects were computed from (inf when nothing within the ray length).
    """

    thrust_ratio: float = 1.0
    ground_ratio: float = 1.0
    ceiling_ratio: float = 1.0
    vertex_ratio: float = 1.0
    wall_force_ned_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    prop_height_m: float = math.inf
    ceiling_distance_m: float = math.inf
    wall_distances_m: tuple[float, float, float, float] = (math.inf, math.inf, math.inf, math.inf)
