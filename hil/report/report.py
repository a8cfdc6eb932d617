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
    strips: tuple[Path, ...] = ()  # what the stack saw before each collision / the least clearance
    frames_dir: Path | None = None  # the scrubber's tiles, when the bag has camera images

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
.scrub{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
.map{position:relative;display:inline-block;max-width:640px}
.map img{display:block;margin:0}
#marker{position:absolute;width:12px;height:12px;margin:-6px 0 0 -6px;border-radius:50%;
background:#cf222e;border:2px solid #fff;box-shadow:0 0 2px #000;pointer-events:none}
#tile{image-rendering:pixelated;width:256px;height:288px}
#scrub{width:100%;max-width:900px}
.grid{font-size:12px;color:#57606a}
"""

_SCRUB_JS = """
(function () {
  var data = JSON.parse(document.getElementById("frames-data").textContent);
  var slider = document.getElementById("scrub");
  var tile = document.getElementById("tile");
  var info = document.getElementById("scrub-info");
  var marker = document.getElementById("marker");
  var play = document.getElementById("play");
  var m = data.map;
  function fmt(v, d) { return v === null ? "-" : v.toFixed(d); }
  function show(i) {
    var f = data.frames[i];
    tile.src = f.src;
    info.textContent = "t = " + f.t.toFixed(2) + " s   p_coll " + fmt(f.p_coll, 2) +
      "   v_d " + fmt(f.v_d, 2) + " m/s   psi_t " + fmt(f.psi_t, 0) + " deg   (" + (i + 1) + "/" +
      data.frames.length + ")";
    if (m && f.x !== null && f.y !== null) {
      var fx = m.axes[0] + m.axes[2] * (f.x - m.xmin) / (m.xmax - m.xmin);
      var fy = m.axes[1] + m.axes[3] * (f.y - m.ymin) / (m.ymax - m.ymin);
      marker.style.left = (100 * fx) + "%";
      marker.style.top = (100 * (1 - fy)) + "%";
      marker.style.display = "block";
    } else {
      marker.style.display = "none";
    }
  }
  var timer = null;
  function step() {
    var i = (parseInt(slider.value, 10) + 1) % data.frames.length;
    slider.value = i;
    show(i);
  }
  slider.addEventListener("input", function () { show(parseInt(slider.value, 10)); });
  play.addEventListener("click", function () {
    if (timer === null) { timer = setInterval(step, 100); play.textContent = "pause"; }
    else { clearInterval(timer); timer = null; play.textContent = "play"; }
  });
  document.addEventListener("keydown", function (e) {
    var i = parseInt(slider.value, 10);
    if (e.key === "ArrowRight" && i < data.frames.length - 1) { slider.value = i + 1; show(i + 1); }
    if (e.key === "ArrowLeft" && i > 0) { slider.value = i - 1; show(i - 1); }
  });
  show(0);
  document.body.setAttribute("data-scrubber", "ready");
})();
"""


# The page says on <body data-images> how many of its images decoded (a check for browsers and tests).
_IMAGES_JS = """
window.addEventListener("load", function () {
  var ok = 0, bad = 0;
  for (var i = 0; i < document.images.length; i++) {
    var im = document.images[i];
    if (im.complete && im.naturalWidth > 0) { ok++; } else { bad++; }
  }
  document.body.setAttribute("data-images", ok + " shown, " + bad + " broken");
});
"""


def _seen_html(seen: Any, limits: Any, trajectory_name: str) -> str:
    """The strips and the time scrubber (plain JavaScript, no network)."""
    e = html.escape
    if seen is None or not (seen.strips or seen.scrub):
        return "<h2>What the stack saw</h2><p>no camera images recorded</p>"
    strips = "".join(
        f'<figure class="strip" id="strip-{e(m.key)}"><figcaption>{e(m.title)}</figcaption>'
        f'<img src="{e(name)}" alt="strip {e(m.key)}"></figure>' for m, name in seen.strips
    )
    note = "" if seen.view_recorded else (
        "<p class=small>The stack's view (refined depth, weights) was not recorded for this flight.</p>")
    if not seen.scrub:
        return f"<h2>What the stack saw</h2>{note}{strips}"
    from hil.report.plots import TRAJECTORY_AXES

    mp = None if limits is None else {"xmin": limits.xmin, "xmax": limits.xmax, "ymin": limits.ymin,
                                      "ymax": limits.ymax, "axes": list(TRAJECTORY_AXES)}
    data = json.dumps({"map": mp, "frames": _strict(seen.scrub)}, allow_nan=False).replace("</", "<\\/")
    return f"""<h2>What the stack saw</h2>
{note}{strips}
<h3>Time scrubber</h3>
<p class=grid>Tile rows: camera, refined depth (near is red), superpixel weights; left and right.
Arrow keys step one frame.</p>
<div class="scrub">
<div class="map"><img id="scrub-map" src="{e(trajectory_name)}" alt="trajectory"><div id="marker"></div></div>
<div><img id="tile" src="{e(seen.scrub[0]["src"])}" alt="frame"><p id="scrub-info"></p></div>
</div>
<input type="range" id="scrub" min="0" max="{len(seen.scrub) - 1}" value="0" step="1">
<button id="play" type="button">play</button>
<script id="frames-data" type="application/json">{data}</script>
<script>{_SCRUB_JS}</script>"""


def _html(record: FlightRecord, summary: dict[str, Any], paths: ReportPaths, seen: Any = None,
          limits: Any = None) -> str:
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
{_seen_html(seen, limits, paths.trajectory_png.name)}
<h2>Collisions</h2>
{f"<table><tr><th>t [s]</th><th>with</th><th>ENU position [m]</th></tr>{cols}</table>" if cols else "<p>none</p>"}
<h2>Events</h2>
{f"<table><tr><th>t [s]</th><th>kind</th><th>text</th></tr>{events}</table>" if events else "<p>none</p>"}
<h2>All summary values</h2>
<table>{details}</table>
<p class="small">Record: bag/ (rosbag2, MCAP; open in Foxglove or <code>ros2 bag info</code>),
flight.jsonl (every non-image sample), summary.json (this table for machines).</p>
<script>{_IMAGES_JS}</script>
</body></html>
"""


def write_report(record: FlightRecord, world: Any, out_dir: Path, bag: Path | None = None) -> ReportPaths:
    """Write the figures, ``index.html`` and ``summary.json`` of a flight into ``out_dir``.

    ``world`` is the flight's vehicle.worlds.World (None plots without obstacles, taking start
    and goal from the summary). ``bag`` (default ``out_dir/bag`` when it exists) gives the
    camera images and the stack's view for the strips and the time scrubber.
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
    limits = plots.trajectory_map(record, world, paths.trajectory_png)
    seen = None
    bag = bag if bag is not None else (out / "bag" if (out / "bag").is_dir() else None)
    if bag is not None and record.image_counts.get("left_rgb", 0) + record.image_counts.get("right_rgb", 0):
        from dataclasses import replace

        from hil.report.frames import write_seen

        seen = write_seen(record, bag, out)
        paths = replace(paths, strips=tuple(out / name for _m, name in seen.strips), frames_dir=out / "frames")
    plots.plot_velocity_heading(record, paths.velocity_heading_png)
    plots.plot_collision_probability(record, paths.collision_probability_png)
    plots.plot_clearance(record, paths.clearance_png,
                         float(min_clear) if isinstance(min_clear, int | float) else None)
    paths.summary_json.write_text(
        json.dumps(_strict(summary), indent=2, default=_json_default, allow_nan=False) + "\n",
        encoding="utf-8",
    )
    paths.index_html.write_text(_html(record, summary, paths, seen, limits), encoding="utf-8")
    return paths
