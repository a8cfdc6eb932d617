"""Fault-matrix outputs: ``faults.json``, ``faults.md`` and ``faults.png`` (case × behaviour grid)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hil.campaign.report import rate_of  # noqa: E402

if TYPE_CHECKING:
    from hil.scenario import Scenario

BEHAVIOURS = ("no_crash", "stops", "nominal_margin", "refinement_resumes", "failsafe")


def matrix_markdown(rows: list[dict[str, Any]]) -> str:
    head = "| case | flights | collision rate [95 % CI] | goal | " + " | ".join(BEHAVIOURS) + " | verdict |"
    lines = [head, "| " + " | ".join(["---"] * (5 + len(BEHAVIOURS))) + " |"]
    for r in rows:
        cells = []
        for b in BEHAVIOURS:
            e = r["expectations"].get(b)
            cells.append("–" if e is None else ("pass" if e["passed"] else "**FAIL**")
                         + (f" ({e['flights_ok']})" if e and e.get("flights_ok") else ""))
        verdict = "PASS" if r["passed"] else "**FAIL**"
        lines.append(f"| {r['case']} | {r['flights']} | {rate_of(r['collision']).format()} | {r['goal']}/{r['flights']} | "
                     + " | ".join(cells) + f" | {verdict} |")
    return "\n".join(lines) + "\n"


def plot_matrix(rows: list[dict[str, Any]], path: Path) -> Path:
    """Grid: cases down, expected behaviours across; green pass, red fail, grey not expected."""
    grid = np.full((len(rows), len(BEHAVIOURS)), np.nan)
    for i, r in enumerate(rows):
        for j, b in enumerate(BEHAVIOURS):
            e = r["expectations"].get(b)
            if e is not None:
                grid[i, j] = 1.0 if e["passed"] else 0.0
    fig, ax = plt.subplots(figsize=(7.5, 0.32 * len(rows) + 1.6))
    cmap = matplotlib.colors.ListedColormap(["#d9534f", "#5cb85c"]).with_extremes(bad="#dddddd")
    ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(BEHAVIOURS)), BEHAVIOURS, rotation=25, ha="right")
    labels = [f"{r['case']}  (coll {rate_of(r['collision']).format().split(' (')[0]})" for r in rows]
    ax.set_yticks(range(len(rows)), labels, fontsize=8)
    ax.set_title("fault matrix: expected behaviour per case (green pass, red fail, grey n/a)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_matrix_outputs(base: Scenario, rows: list[dict[str, Any]], out: Path, *,
                         flights_per_case: int, seed: int) -> dict[str, Path]:
    files = {"faults_png": plot_matrix(rows, out / "faults.png")}
    verdict = "PASS" if all(r["passed"] for r in rows) else "FAIL"
    md = [f"# Fault matrix on {base.name} ({flights_per_case} field(s) per case, seed {seed}): {verdict}", "",
          matrix_markdown(rows), "", "![fault matrix](faults.png)", "", "## Failures", ""]
    for r in rows:
        for b, e in r["expectations"].items():
            md += [f"- {r['case']} {b}: {f}" for f in e["failures"]]
        md += [f"- {r['case']} harness: {f}" for f in r["harness_errors"]]
    files["faults_md"] = out / "faults.md"
    files["faults_md"].write_text("\n".join(md) + "\n")
    files["faults_json"] = out / "faults.json"
    files["faults_json"].write_text(json.dumps({"scenario": base.name, "seed": seed, "flights_per_case": flights_per_case,
                                                "passed": verdict == "PASS", "rows": rows}, indent=2, default=str) + "\n")
    return files
