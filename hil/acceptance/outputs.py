"""JUnit XML (xml.etree) and the HTML report of an acceptance run."""

from __future__ import annotations

import html
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

PROPERTY_KEYS = ("profile", "verdict", "harness_version", "weights", "weights_sha256", "config", "config_sha256",
                 "rig", "rig_sha256", "vehicle", "vehicle_sha256")


def write_junit(summary: dict[str, Any], outcomes: list[dict[str, Any]], path: Path) -> Path:
    """One ``testsuite`` (the profile), one ``testcase`` per flight (classname = check)."""
    failures = sum(1 for o in outcomes if not o.get("passed") and not o.get("error"))
    errors = sum(1 for o in outcomes if o.get("error"))
    wall = sum(float(o.get("wall_time_s") or 0.0) for o in outcomes)
    root = ET.Element("testsuites", name="hil acceptance", tests=str(len(outcomes)), failures=str(failures),
                      errors=str(errors), time=f"{wall:.3f}")
    suite = ET.SubElement(root, "testsuite", name=f"acceptance.{summary['profile']}", tests=str(len(outcomes)),
                          failures=str(failures), errors=str(errors), time=f"{wall:.3f}",
                          timestamp=str(summary.get("started_utc", "")))
    props = ET.SubElement(suite, "properties")
    for k in PROPERTY_KEYS:
        ET.SubElement(props, "property", name=k, value="" if summary.get(k) is None else str(summary[k]))
    ET.SubElement(props, "property", name="stack_version", value=str(summary["stack_version"]["version"]))
    ET.SubElement(props, "property", name="stack_version_source", value=str(summary["stack_version"]["source"]))
    for o in outcomes:
        case = ET.SubElement(suite, "testcase", classname=f"acceptance.{o['group']}", name=f"{o['group']}[seed={o['seed']}]",
                             time=f"{float(o.get('wall_time_s') or 0.0):.3f}")
        fails = o.get("all_failures", o.get("failures", []))
        if o.get("error"):
            el = ET.SubElement(case, "error", message=str(o["error"])[:500], type="harness")
            el.text = "\n".join(fails)
        elif fails:
            el = ET.SubElement(case, "failure", message=fails[0][:500], type="criteria")
            el.text = "\n".join(fails)
        out = ET.SubElement(case, "system-out")
        out.text = f"flight folder: {o.get('out_dir')}\nsim time {o.get('sim_time_s')} s, min clearance {o.get('min_clearance_m')} m"
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _pinned(summary: dict[str, Any], key: str) -> str:
    """The profile's pinned rig or vehicle file and its hash, or that each check flies its own."""
    if not summary.get(key):
        return "each check's scenario"
    return f"{summary[key]} sha256 {summary.get(key + '_sha256')}"


def write_html(summary: dict[str, Any], outcomes: list[dict[str, Any]], path: Path) -> Path:
    e = html.escape
    verdict = summary["verdict"]
    colour = "#2e7d32" if summary["passed"] else "#c62828"
    prov = [("profile", summary["profile"]), ("stack version", f"{summary['stack_version']['version']} "
             f"({summary['stack_version']['source']})"), ("stack command", summary.get("stack_command") or "default"),
            ("weights", f"{summary.get('weights')} sha256 {summary.get('weights_sha256')}"),
            ("config", f"{summary.get('config')} sha256 {summary.get('config_sha256')}"),
            ("rig", _pinned(summary, "rig")), ("vehicle", _pinned(summary, "vehicle")),
            ("harness version", summary["harness_version"]), ("started (UTC)", summary["started_utc"]),
            ("wall time", f"{summary['wall_time_s']} s")]
    rows = []
    for c in summary["checks"]:
        rows.append(f"<tr class='check'><td colspan='6'><b>{e(c['name'])}</b> ({e(c['scenario'])}) {e(c['description'])}: "
                    f"{'PASS' if c['passed'] else 'FAIL'} ({c['failed_flights']}/{c['flights']} failed, "
                    f"{c['allowed_failed_flights']} allowed)</td></tr>")
        for o in outcomes:
            if o["group"] != c["name"]:
                continue
            link = o.get("report")
            name = f"<a href='{e(link)}'>seed {o['seed']}</a>" if link else f"seed {o['seed']}"
            fails = "<br>".join(e(f) for f in o.get("all_failures", [])) or "—"
            ttg = o.get("time_to_goal_s")
            clr = o.get("min_clearance_m")
            rows.append(f"<tr><td>{name}</td><td>{'pass' if o.get('passed') else '<b>FAIL</b>'}</td>"
                        f"<td>{'–' if ttg is None else f'{ttg:.1f} s'}</td><td>{'–' if clr is None else f'{clr:.2f} m'}</td>"
                        f"<td>{e(str(o.get('stack_exit_code')))}</td><td>{fails}</td></tr>")
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>acceptance {e(summary['profile'])}: {verdict}</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:4px 8px}}
tr.check td{{background:#f2f2f2}} .verdict{{color:white;background:{colour};padding:6px 14px;display:inline-block}}</style></head><body>
<h1>Pre-flight acceptance: <span class="verdict">{verdict}</span></h1>
<table>{''.join(f'<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>' for k, v in prov)}</table>
<h2>Flights</h2>
<table><tr><th>flight</th><th>result</th><th>time to goal</th><th>min clearance</th><th>stack exit</th><th>failures</th></tr>
{''.join(rows)}</table>
<p>Machine-readable: acceptance.json, junit.xml.</p></body></html>
"""
    path.write_text(doc, encoding="utf-8")
    return path
