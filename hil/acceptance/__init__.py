"""The pre-flight acceptance suite: profiles, the run, JUnit XML / HTML / JSON outputs."""

from hil.acceptance.profile import (
    AcceptanceCheck,
    AcceptanceProfile,
    AcceptanceProfileError,
    Thresholds,
    check_scenario,
    load_profile,
)
from hil.acceptance.suite import AcceptanceResult, run_acceptance, sha256_file, stack_version

__all__ = [
    "AcceptanceCheck", "AcceptanceProfile", "AcceptanceProfileError", "AcceptanceResult", "Thresholds",
    "check_scenario", "load_profile", "run_acceptance", "sha256_file", "stack_version",
]
