"""Validators for the project's frozen config dataclasses: each raises a ConfigError that names the key.

Used in ``__post_init__`` of every config and scenario dataclass (``companion.config``, ``sitl.scenarios``,
``companion.geometry.CameraModel``).  A leaf: it imports only ``companion.errors``.
"""

from __future__ import annotations

import math

from companion.errors import ConfigError

__all__ = ["check_finite", "check_nonnegative", "check_positive", "check_probability", "check_seed", "require"]


def require(cond: bool, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` unless ``cond``."""
    if not cond:
        raise ConfigError(message)


def check_finite(name: str, value: float) -> None:
    require(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value),
            f"{name} must be a finite number, got {value!r}")


def check_nonnegative(name: str, value: float) -> None:
    check_finite(name, value)
    require(value >= 0, f"{name} must be >= 0, got {value!r}")


def check_positive(name: str, value: float) -> None:
    check_finite(name, value)
    require(value > 0, f"{name} must be > 0, got {value!r}")


def check_probability(name: str, value: float) -> None:
    check_finite(name, value)
    require(0.0 <= value <= 1.0, f"{name} must be in [0, 1], got {value!r}")


def check_seed(name: str, value: int) -> None:
    require(isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 2**63,
            f"{name} must be a whole number in 0 .. 2**63-1, got {value!r}")
