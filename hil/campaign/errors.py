"""Errors of campaigns and fault matrices (part of the harness' hierarchy)."""

from __future__ import annotations

from hil.errors import HilError, ScenarioError


class CampaignError(HilError):
    """A campaign could not run (bad arguments, no scheduler, every flight failed to start)."""


class FieldError(ScenarioError):
    """No valid obstacle field could be drawn from a scenario's distribution."""
