"""Exceptions raised by voroflock_env.

Every error a user can cause derives from :class:`VoroflockError`, so callers (the CLI in
particular) can catch one class and print one readable line.  Each subclass also derives from
the builtin that best describes it (``ValueError``), so generic code keeps working.
"""

from __future__ import annotations


class VoroflockError(Exception):
    """Base class of every error voroflock_env raises on purpose."""


class ConfigError(VoroflockError, ValueError):
    """A scenario or parameter value is malformed, missing, unknown or out of range.

    The message names the source (file or object), the field and what was expected.
    """


class GoalError(VoroflockError, ValueError):
    """The goal is outside the map bounds, inside an (inflated) obstacle, or unreachable."""


class ConfigurationError(VoroflockError, ValueError):
    """A vehicle configuration is invalid: non-finite positions, two vehicles closer than
    twice the radius, or a vehicle inside an obstacle.  The message names the vehicle index
    and the offending value."""


class EnvStateError(VoroflockError, RuntimeError):
    """The env was used out of order: ``step()`` before ``reset()``, after the episode ended, or
    after ``close()``."""
