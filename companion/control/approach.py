"""Commands while aligning on an opening: the forward speed toward the middle of a depth band, and the
command coasted on while the opening is out of view for a moment.  Pure.
"""

from __future__ import annotations

import math

from companion.control.decisions import ControllerSettings
from companion.control.search import HeightWindow
from vehicles.base import HOVER, BodyVelocity


def approach_speed(depth_m: float, band_m: tuple[float, float], y_abs_m: float, z_abs_m: float,
                   gain_per_s: float, max_m_s: float, s: ControllerSettings) -> float:
    """Forward speed towards the middle of the band (lo, hi): proportional to the depth error (``gain_per_s``
    scheduled on the dead time), at most ``max_m_s`` (the paper's C), at least ``min_approach_m_s`` while
    outside the band by more than its width, backwards if too close; slower while far off the centre line
    (|Y|, |Z|), so that the opening stays in view."""
    lo, hi = band_m
    mid = 0.5 * (lo + hi)
    v = gain_per_s * (depth_m - mid)
    if abs(depth_m - mid) > 1.5 * (hi - lo):
        v = math.copysign(max(s.min_approach_m_s, abs(v)), v)
    v = max(-max_m_s, min(max_m_s, v))
    if v > 0:
        off = max(y_abs_m, z_abs_m) / s.slow_when_off_by_m
        v *= min(1.0, max(0.25, 1.0 - off))
    return v


def coast(last: BodyVelocity, in_grace: bool, heights: HeightWindow | None, height_m: float | None) -> BodyVelocity:
    """During the grace time (``in_grace``) the last lateral/vertical command without going forward; then
    hover.  With ``heights`` (outside) the vertical command never takes the vehicle under the window."""
    cmd = BodyVelocity(min(0.0, last.forward_m_s), last.right_m_s, last.down_m_s, 0.0) if in_grace else HOVER
    if heights is not None:
        cmd = BodyVelocity(cmd.forward_m_s, cmd.right_m_s, heights.guard(cmd.down_m_s, height_m), 0.0)
    return cmd
