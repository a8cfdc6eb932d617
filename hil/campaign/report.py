"""Campaign outputs: ``campaign.json`` (table + timing), ``campaign.md``, histograms, worst reports."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hil.campaign.execute import write_text_atomic  # noqa: E402
from hil.campaign.stats import Rate  # noqa: E402

if TYPE_CHECKING:
    from hil.campaign.campaign import CampaignConfig
    from hil.scenario import Scenario


def rate_of(d: dict[str, Any]) -> Rate:
    return Rate(int(d["k"]), int(d["n"]), float(d["ci_lo"]), float(d["ci_hi"]), float(d["confidence"]))


def _fmt(x: Any, unit: str = "") -> str:
    return "–" if x is None else f"{float(x):.2f}{unit}"


def markdown_table(table: dict[str, Any]) -> str:
    """The campaign table as GitHub markdown (one row per variant)."""
    conf = 95
    rows = [
        f"| variant | flights | harness errors | collision rate [{conf} % CI] | success rate [{conf} % CI] "
        "| goal reached | time to goal median / p95 (s) | min clearance median / min (m) "
        "| left the field | path / straight median |",
        "| --- | ---: | ---: | --- | --- | --- | --- | --- | --- | ---: |",
    ]
    for name, v in table["variants"].items():
        ttg, clr = v["time_to_goal_s"], v["min_clearance_m"]
        left = rate_of(v["left_field"]).format() if "left_field" in v else "–"
        ratio = _fmt(v["path_ratio"]["median"]) if "path_ratio" in v else "–"
        rows.append(
            f"| {name} | {v['flights']} | {v['harness_errors']} | {rate_of(v['collision']).format()} "
            f"| {rate_of(v['success']).format()} | {rate_of(v['goal']).format()} "
            f"| {_fmt(ttg['median'])} / {_fmt(ttg['p95'])} | {_fmt(clr['median'])} / {_fmt(clr['min'])} "
            f"| {left} | {ratio} |"
        )
    return "\n".join(rows) + "\n"


def _fields(idx: list[int], n_max: int = 12) -> str:
    if not idx:
        return "–"
    shown = ", ".join(str(i) for i in idx[:n_max])
    return shown + (f", … ({len(idx)})" if len(idx) > n_max else "")


def paired_markdown(table: dict[str, Any]) -> str:
    """Each variant against ``avoidance`` on the same fields (``table["paired"]``); "" when there is none."""
    paired = table.get("paired") or {}
    if not paired:
        return ""
    rows = [
        "| variant vs avoidance | fields | collisions: avoidance / variant | collided only with avoidance "
        "| collided only with variant | exact McNemar p | goals: avoidance / variant | goal only with avoidance "
        "| goal only with variant | exact McNemar p |",
        "| --- | ---: | --- | --- | --- | ---: | --- | --- | --- | ---: |",
    ]
    for name, d in paired.items():
        c, g = d["collision"], d["goal_reached"]
        rows.append(
            f"| {name} | {d['fields']} | {c['reference']} / {c['variant']} | {_fields(c['only_reference'])} "
            f"| {_fields(c['only_variant'])} | {c['exact_p']:.3f} | {g['reference']} / {g['variant']} "
            f"| {_fields(g['only_reference'])} | {_fields(g['only_variant'])} | {g['exact_p']:.3f} |"
        )
    return "\n".join(rows) + "\n"


def _machine(timing: dict[str, Any]) -> str:
    m = timing.get("machine")
    if not m:
        return ""
    wide = [f for f in m.get("isa", []) if f in ("avx2", "avx512f")]
    return f" on {m['cpu']} ({m['cores']} cores{', ' + ', '.join(wide) if wide else ''})"


def _deg(x: Any) -> str:
    return "–" if x is None else f"{float(x):+.0f}°"


def contacts_markdown(table: dict[str, Any], n_max: int = 20) -> str:
    """Where and how each variant was hit (``contacts`` of the table); "" when nothing collided."""
    variants = {k: v["contacts"] for k, v in table["variants"].items() if v.get("contacts", {}).get("collisions")}
    if not variants:
        return ""
    rows = ["| variant | collisions | front (≤ 45° off the nose) | side (45-135°) | rear | flew into it (closing > 0.1 m/s) |",
            "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for name, c in variants.items():
        rows.append(f"| {name} | {c['collisions']} | {c['front']} | {c['side']} | {c['rear']} | {c['flew_into']} |")
    rows += ["", "| variant | field | obstacle | t (s) | speed (m/s) | contact off the nose | off the velocity "
             "| closing (m/s) |", "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
    for name, c in variants.items():
        for g in c["flights"][:n_max]:
            rows.append(f"| {name} | {g['index']} | {g['other']} | {g['t_s']:.2f} | {g['speed_mps']:.2f} "
                        f"| {_deg(g['bearing_nose_deg'])} | {_deg(g['bearing_velocity_deg'])} | {_fmt(g['closing_mps'])} |")
        if len(c["flights"]) > n_max:
            rows.append(f"| {name} | … {len(c['flights']) - n_max} more in campaign.json | | | | | | |")
    return "\n".join(rows) + "\n"


def plot_histograms(table_outcomes: dict[str, list[dict[str, Any]]], key: str, xlabel: str, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    any_data = False
    for name, outs in table_outcomes.items():
        vals = [float(o[key]) for o in outs if o.get(key) is not None and not o.get("error")]
        if vals:
            any_data = True
            ax.hist(vals, bins=min(30, max(5, len(vals) // 4)), alpha=0.55, label=f"{name} (n={len(vals)})")
    if not any_data:
        ax.text(0.5, 0.5, f"no {xlabel} values", ha="center", va="center", transform=ax.transAxes)
    else:
        ax.legend()
    ax.set_xlabel(xlabel)
    ax.set_ylabel("flights")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_worst_reports(table: dict[str, Any], out: Path, scenarios: dict[str, Any]) -> dict[str, str]:
    """Flight reports (hil.report) for the worst flights; returns folder -> index.html (relative)."""
    from hil.record import RecordError, load_record
    from hil.report import write_report
    from hil.scenario import world_spec
    from vehicle.worlds import generate_world

    links: dict[str, str] = {}
    for v in table["variants"].values():
        for w in v["worst"]:
            folder = out / w["folder"]
            if w["folder"] in links:
                continue
            try:
                rec = load_record(folder)
            except (RecordError, OSError, ValueError):
                continue
            sc = scenarios.get(w["folder"])
            world = None
            if sc is not None:
                try:
                    world = generate_world(world_spec(sc.world), seed=int(w["seed"]))
                except Exception:  # the report still draws the trajectory without obstacles
                    world = None
            write_report(rec, world, folder)
            links[w["folder"]] = str(Path(w["folder"]) / "index.html")
    return links


def write_campaign_outputs(
    base: Scenario, cfg: CampaignConfig, table: dict[str, Any], timing: dict[str, Any],
    outcomes: list[dict[str, Any]], out: Path,
) -> dict[str, Path]:
    from hil.scenario import scenario_from_dict

    by_variant: dict[str, list[dict[str, Any]]] = {}
    for o in outcomes:
        by_variant.setdefault(o["group"], []).append(o)
    files = {
        "time_to_goal_png": plot_histograms(by_variant, "time_to_goal_s", "time to goal (s)", out / "time_to_goal.png"),
        "min_clearance_png": plot_histograms(by_variant, "min_clearance_m", "minimum clearance (m)", out / "min_clearance.png"),
    }
    links: dict[str, str] = {}
    if cfg.write_worst_reports:
        scenarios: dict[str, Any] = {}
        for folder in {w["folder"] for v in table["variants"].values() for w in v["worst"]}:
            job_sc = out / folder / "scenario.json"
            if job_sc.exists():
                scenarios[folder] = scenario_from_dict(json.loads(job_sc.read_text()), job_sc)
        links = write_worst_reports(table, out, scenarios)
    md = [f"# Campaign: {base.name}, {table['flights_per_variant']} fields, seed {table['campaign_seed']}", "",
          markdown_table(table), "",
          f"Fields digest `{table['fields_digest'][:16]}` (every variant flew the same fields). "
          f"Wall time {timing['wall_time_s']:.0f} s for {timing['flights']} flights "
          f"({timing['flights_per_minute']} flights/min){_machine(timing)}.", "",
          "![time to goal](time_to_goal.png)", "", "![min clearance](min_clearance.png)", ""]
    if table.get("paired"):
        md += ["## Field by field against avoidance", "",
               "The fields (by index) where only one of the two collided or reached the goal; the exact McNemar "
               "test is a two-sided binomial test of those fields at 1/2.", "", paired_markdown(table), ""]
    contacts = contacts_markdown(table)
    if contacts:
        md += ["## How the collisions happened", "",
               "The first contact of each collided flight, from the truth at that instant: the contact point's "
               "bearing off the nose (positive left) and off the velocity, the speed, and the velocity's component "
               "toward the contact point (above 0: the vehicle flew into it; at or below 0: it was brushed "
               "sideways, or something moved into it).", "", contacts, ""]
    md += ["## Worst flights", ""]
    for name, v in table["variants"].items():
        md.append(f"### {name}")
        for w in v["worst"]:
            target = links.get(w["folder"], w["folder"])
            why = "; ".join(w["failures"]) or "passed"
            md.append(f"- field {w['index']} (seed {w['seed']}), min clearance {_fmt(w['min_clearance_m'], ' m')}: "
                      f"[{w['folder']}]({target}) — {why}")
        md.append("")
    files["campaign_md"] = out / "campaign.md"
    write_text_atomic(files["campaign_md"], "\n".join(md) + "\n")
    files["campaign_json"] = out / "campaign.json"  # last, whole or not at all: the run is complete
    write_text_atomic(files["campaign_json"], json.dumps({"table": table, "timing": timing, "worst_reports": links},
                                                         indent=2, default=str) + "\n")
    return files
