"""The CI fault matrix: nominal, left camera off, both cameras off, stack killed; closed loop."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.campaign import run_matrix
from hil.campaign.matrix import REDUCED_CASES
from hil.scenario import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def test_reduced_fault_matrix(tmp_path: Path) -> None:
    res = run_matrix(load_scenario("forest_25x25"), reduced=True, out_dir=tmp_path, workers=2, seed=0)
    rows = {r["case"]: r for r in res.rows}
    assert set(rows) == set(REDUCED_CASES)
    assert (tmp_path / "faults.png").stat().st_size > 1000 and (tmp_path / "faults.json").exists()
    failures = {f"{name}/{b}": e["failures"] for name, r in rows.items() for b, e in r["expectations"].items() if not e["passed"]}
    errors = {name: r["harness_errors"] for name, r in rows.items() if r["harness_errors"]}
    assert not errors, errors
    assert not failures, failures
