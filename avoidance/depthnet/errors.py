"""Errors of the monocular depth network (avoidance/depthnet)."""

from __future__ import annotations


class DepthNetError(Exception):
    """Base class of every error raised by avoidance.depthnet."""


class DepthNetConfigError(DepthNetError):
    """A model configuration (preset name, sizes) is invalid."""


class WeightsError(DepthNetError):
    """Weights could not be found, read, or do not match the model."""


class InputImageError(DepthNetError):
    """An input image has the wrong shape, dtype or resolution."""
