"""The report folder of a flight: PNG figures, index.html with the summary, summary.json."""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.errors import HilError
from hil.record.record import FlightRecord
from hil.report import plots
from hil.report.summary import summarize, summary_rows


class ReportError(HilError):
    """The report could not be written."""


@dataclass(frozen=True)
class ReportPaths:
    index_html: Path
    summary_json: Path
    trajectory_png: Path
    velocity_heading_png: Path
    collision_probability_png: Path
    clearance_png: Path

    @property
    def pngs(self) -> list[Path]:
        return [self.trajectory_png, self.velocity_heading_png, self.collision_probability_png,
                self.clearance_png]


def _json_default(x: Any) -> Any:
    if hasattr(x, "tolist"):
        return x.tolist()
    return str(x)


def _strict(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _strict(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_strict(v) for v in x]
    return x


_CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#24292f}
h1{font-size:1.5em} table{border-collapse:collapse;margin:1em 0}
td,th{border:1px solid #d0d7de;padding:4px 10px;text-align:left;font-size:14px}
td.v{text-align:right;font-variant-numeric:tabular-nums}
.pass{color:#1a7f37}.fail{color:#cf222e} img{max-width:100%;border:1px solid #d0d7de;margin:0.5em 0}
.small{font-size:12px;color:#57606a}
"""


def _html(record: FlightRecord, summary: dict[str, Any], paths: ReportPaths) -> str:
    e = html.escape
    title = str(summary.get("scenario") or "flight")
    if "seed" in summary:
        title += f" (seed {summary['seed']})"
    verdict = ""
    if "passed" in summary:
        ok = bool(summary["passed"])
        verdict = f'<p class="{"pass" if ok else "fail"}"><b>{"PASS" if ok else "FAIL"}</b></p>'
    failures = "".join(f"<li>{e(str(f))}</li>" for f in summary.get("failures") or [])
    rows = "".join(f"<tr><th>{e(k)}</th><td class=v>{e(v)}</td></tr>" for k, v in summary_rows(summary))
    details = "".join(
        f"<tr><th>{e(str(k))}</th><td>{e(json.dumps(_strict(v), default=_json_default))}</td></tr>"
        for k, v in sorted(summary.items()) if k != "failures"
    )
    events = "".join(
        f"<tr><td class=v>{ev.t_ns / 1e9:.3f}</td><td>{e(ev.kind)}</td><td>{e(ev.text)}</td></tr>"
        for ev in record.events
    )
    cols = "".join(
        f"<tr><td class=v>{c.t_ns / 1e9:.3f}</td><td>{e(c.other)}</td>"
        f"<td>{c.position_enu[0]:.2f}, {c.position_enu[1]:.2f}, {c.position_enu[2]:.2f}</td></tr>"
        for c in record.collisions
    )
    figs = "".join(
        f'<figure><img src="{e(p.name)}" alt="{e(p.stem)}"></figure>' for p in paths.pngs
    )
    incomplete = (
        "" if record.complete else
        '<p class="fail">The recording was not closed (the flight was killed); this report '
        "shows it up to its last sample.</p>"
    )
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title><style>{_CSS}</style></head>
<body>
<h1>{e(title)}</h1>
{verdict}{incomplete}
{f"<ul class=fail>{failures}</ul>" if failures else ""}
<table>{rows}</table>
{figs}
<h2>Collisions</h2>
{f"<table><tr><th>t [s]</th><th>with</th><th>ENU position [m]</th></tr>{cols}</table>" if cols else "<p>none</p>"}
<h2>Events</h2>
{f"<table><tr><th>t [s]</th><th>kind</th><th>text</th></tr>{events}</table>" if events else "<p>none</p>"}
<h2>All summary values</h2>
<table>{details}</table>
<p class="small">Record: bag/ (rosbag2, MCAP; open in Foxglove or <code>ros2 bag info</code>),
flight.jsonl (every non-image sample), summary.json (this table for machines).</p>
</body></html>
"""


def write_report(record: FlightRecord, world: Any, out_dir: Path) -> ReportPaths:
    """Write the figures, ``index.html`` and ``summary.json`` of a flight into ``out_dir``.

    ``world`` is the flight's vehicle.worlds.World (None plots without obstacles, taking start
    and goal from the summary).
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReportError(f"cannot create report folder {out}: {err}") from err
    summary = summarize(record)
    paths = ReportPaths(
        index_html=out / "index.html",
        summary_json=out / "summary.json",
        trajectory_png=out / "trajectory.png",
        velocity_heading_png=out / "velocity_heading.png",
        collision_probability_png=out / "collision_probability.png",
        clearance_png=out / "clearance.png",
    )
    min_clear = summary.get("min_clearance_required_m")
    plots.plot_trajectory(record, world, paths.trajectory_png)
    plots.plot_velocity_heading(record, paths.velocity_heading_png)
    plots.plot_collision_probability(record, paths.collision_probability_png)
    plots.plot_clearance(record, paths.clearance_png,
                         float(min_clear) if isinstance(min_clear, int | float) else None)
    paths.summary_json.write_text(
        json.dumps(_strict(summary), indent=2, default=_json_default, allow_nan=False) + "\n",
        encoding="utf-8",
    )
    paths.index_html.write_text(_html(record, summary, paths), encoding="utf-8")
    return paths
