"""Vehicle dynamics: ideal integrators (the paper's Section V.A)."""

from .integrator import resolve_moves

__all__ = ["resolve_moves"]
