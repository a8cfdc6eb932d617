"""Collision-rate campaigns over randomized fields, and the fault-injection matrix."""

from hil.campaign.campaign import (
    BASELINES,
    VARIANT_AVOIDANCE,
    VARIANT_ORACLE,
    VARIANT_STRAIGHT,
    CampaignConfig,
    CampaignResult,
    run_campaign,
    variant_scenario,
)
from hil.campaign.errors import CampaignError, FieldError
from hil.campaign.execute import FlightJob, execute, run_job
from hil.campaign.fields import FieldDraw, FieldJitter, draw_field
from hil.campaign.matrix import FaultCase, MatrixResult, matrix_cases, run_matrix
from hil.campaign.stats import Rate, wilson_interval

__all__ = [
    "BASELINES", "VARIANT_AVOIDANCE", "VARIANT_ORACLE", "VARIANT_STRAIGHT",
    "CampaignConfig", "CampaignError", "CampaignResult", "FaultCase", "FieldDraw", "FieldError",
    "FieldJitter", "FlightJob", "MatrixResult", "Rate", "draw_field", "execute", "matrix_cases",
    "run_campaign", "run_job", "run_matrix", "variant_scenario", "wilson_interval",
]
