"""The paper's-law configuration is the shipped one with only the command law changed, so the
"paper vs ours" table compares laws, nothing else."""

from __future__ import annotations

from avoidance.config import DEFAULT_CONFIG_PATH, load_config


def test_paper_law_config_differs_from_the_default_only_in_the_law() -> None:
    default = load_config()
    paper = load_config(DEFAULT_CONFIG_PATH.parent / "paper_law.yaml")
    assert default.avoid.law == "corridor" and paper.avoid.law == "paper"
    assert paper.model_copy(update={"avoid": paper.avoid.model_copy(update={"law": "corridor"})}) == default
