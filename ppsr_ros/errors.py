"""Exception classes of ppsr_ros."""

from __future__ import annotations

__all__ = ['BagError', 'ModelError', 'PpsrError']


class PpsrError(Exception):
    """Base class of every error ppsr_ros raises on bad input."""


class BagError(PpsrError):
    """A bag that cannot be read, written or used (names the file and what is wrong)."""


class ModelError(PpsrError):
    """A model file that cannot be loaded or does not fit what it is asked to do."""
