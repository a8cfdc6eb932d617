"""Errors of the flight recorder and of reading records back."""

from __future__ import annotations

from hil.errors import HilError


class RecordError(HilError):
    """A flight record could not be written or read (bad input, missing or corrupt files)."""
