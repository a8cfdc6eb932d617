"""``hil acceptance``: fly a profile against one stack build, weights and config; go / no-go.

Outputs in the run folder: ``junit.xml`` (one testcase per flight, properties naming the build),
``report.html`` (verdict, provenance, one row per flight linked to its flight report),
``acceptance.json`` (the same, for machines) and ``flights/<check>/<seed>/`` (record + report).

Provenance, so a flight can be traced to the acceptance run that cleared it: the stack's version
(the output of ``STACK_COMMAND --version``; when that fails, the installed distribution's
version, marked as such), sha256 of the weights file and of the stack config file (None when not
given: the stack's built-in defaults), and the harness version (hil.__version__).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from hil import __version__ as HARNESS_VERSION
from hil.acceptance.profile import AcceptanceProfile, AcceptanceProfileError, check_scenario
from hil.campaign.execute import FlightJob, FlyFn, execute
from hil.campaign.matrix import check_no_crash

DISTRIBUTION = "wide-stereo-hil"
WEIGHTS_FLAG = "--weights"


def sha256_file(path: Path | None) -> str | None:
    if path is None:
        return None
    h = hashlib.sha256()
    try:
        with Path(path).open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise AcceptanceProfileError(f"{path}: cannot read to hash it: {exc}") from exc
    return h.hexdigest()


def stack_version(stack_command: list[str] | None, timeout_s: float = 60.0) -> dict[str, str]:
    """``{"version": ..., "source": ...}`` of the stack that will fly."""
    argv = [*(stack_command or [sys.executable, "-m", "avoidance"]), "--version"]
    try:
        p = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, check=False)
        text = (p.stdout.strip() or p.stderr.strip()).splitlines()
        if p.returncode == 0 and text:
            return {"version": text[-1].strip(), "source": " ".join(argv)}
    except (OSError, subprocess.TimeoutExpired):
        pass
    try:
        return {"version": importlib.metadata.version(DISTRIBUTION), "source": f"distribution {DISTRIBUTION} (--version failed)"}
    except importlib.metadata.PackageNotFoundError:
        return {"version": "unknown", "source": f"{' '.join(argv)} failed and {DISTRIBUTION} is not installed"}


@dataclass
class AcceptanceResult:
    passed: bool
    summary: dict[str, Any]
    checks: list[dict[str, Any]]
    outcomes: list[dict[str, Any]]
    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    harness_failed: bool = False


class _AcceptanceChecks:
    """Per-flight extra check (picklable): the stack did not crash, unless the check kills it."""

    def __init__(self, no_crash: dict[str, bool]) -> None:
        self.no_crash = no_crash

    def __call__(self, job: FlightJob, sc: Any, record: Any, summary: dict[str, Any]) -> dict[str, list[str]]:
        if not self.no_crash.get(job.group, True):
            return {}
        if record is None:
            return {"stack_no_crash": ["no record of the flight"]}
        log = Path(job.out_dir) / "stack.log"
        return {"stack_no_crash": check_no_crash(record, log.read_text(errors="replace") if log.exists() else "")}


def run_acceptance(
    profile: AcceptanceProfile,
    *,
    out_dir: Path,
    stack_command: list[str] | None = None,
    weights: Path | None = None,
    config: Path | None = None,
    workers: int | None = None,
    fly_fn: FlyFn | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    write_flight_reports: bool = True,
) -> AcceptanceResult:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    for what, p in (("weights", weights), ("config", config)):
        if p is not None and not Path(p).is_file():
            raise AcceptanceProfileError(f"--{what} {p}: no such file")
    provenance = {
        "profile": profile.name,
        "stack_command": stack_command,
        "stack_version": stack_version(stack_command),
        "weights": None if weights is None else str(weights),
        "weights_sha256": sha256_file(weights),
        "config": None if config is None else str(config),
        "config_sha256": sha256_file(config),
        "rig": profile.rig,
        "rig_sha256": sha256_file(Path(profile.rig)) if profile.rig and Path(profile.rig).is_file() else None,
        "vehicle": profile.vehicle,
        "vehicle_sha256": sha256_file(Path(profile.vehicle)) if profile.vehicle and Path(profile.vehicle).is_file() else None,
        "harness_version": HARNESS_VERSION,
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    extra = [WEIGHTS_FLAG, str(Path(weights).resolve())] if weights is not None else []
    jobs: list[FlightJob] = []
    for c in profile.checks:
        sc = check_scenario(c, stack_config=None if config is None else str(Path(config).resolve()),
                            extra_stack_args=extra, rig=profile.rig, vehicle=profile.vehicle)
        for s in c.seeds:
            jobs.append(FlightJob(key=f"{c.name}/{s}", group=c.name, index=s, seed=s,
                                  scenario=sc.model_copy(update={"seed": s}).model_dump(mode="json"),
                                  out_dir=str(out / "flights" / c.name / f"seed{s}"), stack_command=stack_command,
                                  frame_timeout_s=30.0))
    no_crash = {c.name: c.thresholds.stack_no_crash and not c.thresholds.expect_failsafe for c in profile.checks}
    outcomes = execute(jobs, workers=workers, fly_fn=fly_fn, extra_checks=_AcceptanceChecks(no_crash), on_done=on_done)
    checks = []
    for c in profile.checks:
        outs = [o for o in outcomes if o["group"] == c.name]
        for o in outs:
            o["all_failures"] = list(o.get("failures", [])) + [f for fs in o.get("checks", {}).values() for f in fs]
            o["passed"] = not o["all_failures"]
        n_failed = sum(1 for o in outs if not o["passed"])
        checks.append({"name": c.name, "scenario": c.scenario, "description": c.description, "seeds": c.seeds,
                       "flights": len(outs), "failed_flights": n_failed,
                       "allowed_failed_flights": c.thresholds.max_failed_flights,
                       "passed": n_failed <= c.thresholds.max_failed_flights})
    harness_failed = any("traceback" in o for o in outcomes)
    passed = all(c["passed"] for c in checks) and not harness_failed
    summary = {**provenance, "verdict": "GO" if passed else "NO-GO", "passed": passed,
               "wall_time_s": round(time.monotonic() - t0, 1), "checks": checks,
               "flights": [{k: o.get(k) for k in ("key", "group", "seed", "passed", "all_failures", "success", "collision",
                                                  "goal_reached", "time_to_goal_s", "min_clearance_m", "sim_time_s",
                                                  "wall_time_s", "stack_exit_code", "trajectory_digest", "out_dir")}
                           for o in outcomes]}
    if write_flight_reports:
        _write_flight_reports(outcomes, out)
    from hil.acceptance.outputs import write_html, write_junit

    res = AcceptanceResult(passed=passed, summary=summary, checks=checks, outcomes=outcomes, out_dir=out,
                           harness_failed=harness_failed)
    res.files["acceptance_json"] = out / "acceptance.json"
    res.files["acceptance_json"].write_text(json.dumps(summary, indent=2, default=str) + "\n")
    res.files["junit_xml"] = write_junit(summary, outcomes, out / "junit.xml")
    res.files["report_html"] = write_html(summary, outcomes, out / "report.html")
    return res


def _write_flight_reports(outcomes: list[dict[str, Any]], out: Path) -> None:
    from hil.record import RecordError, load_record
    from hil.report import write_report
    from hil.scenario import scenario_from_dict, world_spec
    from vehicle.worlds import generate_world

    for o in outcomes:
        folder = Path(o["out_dir"])
        if not o.get("has_record"):
            continue
        try:
            rec = load_record(folder)
            sc = scenario_from_dict(json.loads((folder / "scenario.json").read_text()))
            world = generate_world(world_spec(sc.world), seed=int(o["seed"]))
            write_report(rec, world, folder)
            o["report"] = str((folder / "index.html").relative_to(out))
        except (RecordError, OSError, ValueError) as exc:
            o["report_error"] = str(exc)
