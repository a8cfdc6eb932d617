"""Errors of the offline depth-training tooling (depthtrain)."""

from __future__ import annotations


class DepthTrainError(Exception):
    """Base class of every error raised by depthtrain."""


class DatasetError(DepthTrainError):
    """A data set file is missing, unreadable or has inconsistent arrays."""


class TrainConfigError(DepthTrainError):
    """A training or evaluation configuration is invalid."""
