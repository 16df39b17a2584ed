"""The project's error types.

Every error the project raises on purpose derives from :class:`PassageError`, so a caller can catch the
project's failures with one ``except``.  Timeouts also derive from the built-in :class:`TimeoutError`.
The messages say what went wrong and what to do about it.

This module is a leaf: it imports nothing from the project, so ``vehicles`` and ``sitl`` may use it.
"""

from __future__ import annotations


class PassageError(Exception):
    """Root of every error raised by this project."""


class ConfigError(PassageError, ValueError):
    """A configuration or scenario value is missing, unknown, of the wrong type or impossible."""


class VisionInputError(PassageError, ValueError):
    """An image handed to the vision code is not a usable BGR frame."""


class PassageTimeout(PassageError, TimeoutError):
    """Something the project waited for did not happen in time."""
