"""Collision-rate campaigns: N randomized fields, the stack and two baselines on the same fields.

Variants (each flies every field of the campaign, with the same flight seed):

* ``avoidance``: the scenario's stack as configured (the default stack, or ``--stack-command``).
* ``no_avoidance``: ``stack.kind = straight`` (the harness passes ``--baseline straight``: the
  stack flies straight at the goal). Shows the fields are hard.
* ``oracle_depth``: ``stack.mono = oracle`` with ``--oracle-perfect`` in ``stack.extra_args``
  (undistorted ground-truth depth): the controller's upper bound.
* ``rig_<name>`` (``--rig-variant``, any number): the ``avoidance`` variant on another rig
  (a preset or a rig file), e.g. the paper's field-of-view comparison.
* ``stack_<name>`` (``--stack-variant NAME=COMMAND``, any number): another stack build, config or
  weights (its own command line) on the same fields, e.g. a candidate against the shipped stack.

Every variant beside ``avoidance`` is also compared with it field by field (``table["paired"]``):
the fields where only one of the two collided, and the exact McNemar test on them (a two-sided
binomial test of the discordant fields at 1/2), which is the test for two stacks flown on the same
fields; two independent rates' intervals overlap long after the paired test has decided.

The table (``campaign.json`` ``table`` and ``campaign.md``) is a function of the base scenario,
the campaign seed, N and the jitter: wall-clock figures live in a separate ``timing`` block.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.campaign.errors import CampaignError
from hil.campaign.execute import FlightJob, FlyFn, execute, write_text_atomic
from hil.campaign.fields import FieldDraw, FieldJitter, draw_field
from hil.campaign.stats import Rate
from hil.checks import CONTACT_SECTORS
from hil.scenario import Scenario

VARIANT_AVOIDANCE = "avoidance"
VARIANT_STRAIGHT = "no_avoidance"
VARIANT_ORACLE = "oracle_depth"
BASELINES = (VARIANT_STRAIGHT, VARIANT_ORACLE)
ORACLE_PERFECT_FLAG = "--oracle-perfect"
N_WORST = 5
#: campaign flights end this long (sim s) after the goal, see CampaignConfig.end_after_goal_s
END_AFTER_GOAL_S = 2.0


#: what a campaign writes after its flights; campaign.json, written last, says it is complete
SUMMARY_FILES = ("campaign.json", "campaign.md", "outcomes.jsonl", "time_to_goal.png", "min_clearance.png")

#: rig variants (``hil campaign --rig-variant``) are named this prefix + the preset or file stem
RIG_VARIANT_PREFIX = "rig_"
#: stack variants (``hil campaign --stack-variant NAME=COMMAND``) are named this prefix + NAME
STACK_VARIANT_PREFIX = "stack_"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def stack_variants(specs: Sequence[str]) -> dict[str, list[str]]:
    """Variant name -> stack command line of each ``--stack-variant NAME=COMMAND``."""
    out: dict[str, list[str]] = {}
    for spec in specs:
        name, sep, command = spec.partition("=")
        name = name.strip()
        if not sep or not _NAME_RE.match(name):
            raise CampaignError(f"--stack-variant {spec!r}: expected NAME=COMMAND with NAME of letters, digits, "
                                f"'_', '.' or '-' (e.g. candidate='python -m avoidance --weights w.pt')")
        try:
            argv = shlex.split(command)
        except ValueError as exc:
            raise CampaignError(f"--stack-variant {spec!r}: its command does not parse: {exc}") from exc
        if not argv:
            raise CampaignError(f"--stack-variant {spec!r}: empty command")
        key = STACK_VARIANT_PREFIX + name
        if key in out:
            raise CampaignError(f"--stack-variant {spec!r}: a second variant named {key}")
        out[key] = argv
    return out


def rig_variants(specs: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Variant name -> scenario ``rig`` block of each ``--rig-variant PRESET|FILE``."""
    from hil.errors import ScenarioError
    from hil.scenario import rig_block
    from vehicle.calibration_io import load_rig_file
    from vehicle.errors import ConfigError

    out: dict[str, dict[str, Any]] = {}
    for spec in specs:
        name = RIG_VARIANT_PREFIX + (spec if "/" not in spec and not spec.endswith((".yaml", ".yml")) else Path(spec).stem)
        if name in out:
            raise CampaignError(f"--rig-variant {spec}: a second variant named {name}")
        out[name] = rig_block(spec)
        if "file" in out[name]:  # read it now, not after the fields are drawn
            try:
                load_rig_file(out[name]["file"])
            except ConfigError as exc:
                raise ScenarioError(f"--rig-variant {spec}: {exc}") from exc
    return out


def variant_scenario(base: Scenario, variant: str, rigs: dict[str, dict[str, Any]] | None = None,
                     stacks: dict[str, list[str]] | None = None) -> Scenario:
    """The scenario a variant flies (same world and seed as ``base``); a rig variant (``rigs``)
    is the avoidance variant on another rig, a stack variant (``stacks``) the avoidance variant's
    scenario flown by another command."""
    if variant == VARIANT_AVOIDANCE or (stacks and variant in stacks):
        return base
    if rigs and variant in rigs:
        from hil.scenario import scenario_from_dict

        return scenario_from_dict({**base.model_dump(mode="json"), "rig": rigs[variant]}, f"rig variant {variant}")
    stack = base.stack.model_copy()
    if variant == VARIANT_STRAIGHT:
        stack = stack.model_copy(update={"kind": "straight"})
    elif variant == VARIANT_ORACLE:
        extra = list(stack.extra_args)
        if ORACLE_PERFECT_FLAG not in extra:
            extra.append(ORACLE_PERFECT_FLAG)
        stack = stack.model_copy(update={"mono": "oracle", "kind": "avoidance", "extra_args": extra})
    else:
        raise CampaignError(f"unknown campaign variant {variant!r}; known: {VARIANT_AVOIDANCE}, {', '.join(BASELINES)}")
    return base.model_copy(update={"stack": stack})


@dataclass
class CampaignConfig:
    flights: int
    seed: int = 0
    out_dir: Path = Path("runs/campaign")
    workers: int | None = None
    scheduler: str | None = None
    baselines: bool = True
    jitter: FieldJitter = field(default_factory=FieldJitter)
    stack_command: list[str] | None = None
    confidence: float = 0.95
    n_worst: int = N_WORST
    write_worst_reports: bool = True
    #: a flight ends this long after it reached the goal (its outcome is decided); None flies
    #: each mission to the end, landing included (``hil campaign --full-flights``)
    end_after_goal_s: float | None = END_AFTER_GOAL_S
    #: rig variants flown beside the others on the same fields (name -> rig block, rig_variants())
    rigs: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: stack variants flown beside the others on the same fields (name -> command, stack_variants())
    stacks: dict[str, list[str]] = field(default_factory=dict)


@dataclass
class CampaignResult:
    table: dict[str, Any]
    timing: dict[str, Any]
    outcomes: list[dict[str, Any]]
    out_dir: Path
    files: dict[str, Path]

    def rate(self, variant: str, what: str) -> Rate:
        r = self.table["variants"][variant][what]
        return Rate(r["k"], r["n"], r["ci_lo"], r["ci_hi"], r["confidence"])


def draw_fields(base: Scenario, n: int, seed: int, jitter: FieldJitter) -> list[FieldDraw]:
    return [draw_field(base, seed, i, jitter) for i in range(n)]


def build_jobs(fields: Sequence[FieldDraw], variants: Sequence[str], out_dir: Path,
               stack_command: list[str] | None, end_after_goal_s: float | None = None,
               rigs: dict[str, dict[str, Any]] | None = None,
               stacks: dict[str, list[str]] | None = None) -> list[FlightJob]:
    jobs: list[FlightJob] = []
    for v in variants:
        command = stacks[v] if stacks and v in stacks else stack_command
        for f in fields:
            sc = variant_scenario(f.scenario, v, rigs, stacks)
            jobs.append(FlightJob(
                key=f"{v}/{f.index:04d}", group=v, index=f.index, seed=f.seed,
                scenario=sc.model_dump(mode="json"), out_dir=str(out_dir / "flights" / v / f"{f.index:04d}"),
                world_digest=f.world_digest, factors=f.factors, stack_command=command,
                end_after_goal_s=end_after_goal_s,
            ))
    return jobs


def _r(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), 6)


def _dist(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "min": None, "p5": None, "median": None, "p95": None, "max": None, "mean": None}
    a = np.asarray(values, dtype=float)
    return {"n": len(a), "min": _r(a.min()), "p5": _r(np.percentile(a, 5)), "median": _r(np.median(a)),
            "p95": _r(np.percentile(a, 95)), "max": _r(a.max()), "mean": _r(a.mean())}


def severity(o: dict[str, Any]) -> tuple[int, int, int, float, int]:
    """Sort key, worst first: harness error, collision, goal missed, smallest clearance, index."""
    clear = o.get("min_clearance_m")
    return (0 if o.get("error") else 1, 0 if o.get("collision") else 1, 0 if not o.get("goal_reached") else 1,
            float("inf") if clear is None else float(clear), int(o["index"]))


#: Packages whose numerics a flight depends on (the network, stereo, physics, the estimator).
NUMERIC_PACKAGES = ("numpy", "scipy", "opencv-contrib-python-headless", "onnxruntime", "pybullet", "torch")


def machine_info() -> dict[str, Any]:
    """The machine that flew a campaign: CPU model, its vector extensions and the versions of the
    numeric packages. A flight is the same flight on the same machine; on another CPU the
    network's and OpenCV's kernels may round differently, so two tables say where they came from."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    cpu, isa = platform.processor() or platform.machine(), []
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, val = line.partition(":")
            if key.strip() == "model name":
                cpu = val.strip()
            elif key.strip() == "flags":
                isa = sorted(f for f in val.split() if f.startswith(("avx", "fma", "sse4")))
                break
    except OSError:
        pass
    versions: dict[str, str | None] = {}
    for pkg in NUMERIC_PACKAGES:
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = None
    return {"cpu": cpu, "isa": isa, "cores": os.cpu_count(), "python": platform.python_version(),
            "packages": versions}


def contacts_of(outcomes: list[dict[str, Any]]) -> dict[str, Any]:
    """How the collided flights were hit (``outcome["contact"]``, hil.checks.contact_geometry):
    counts by sector of the contact off the nose, how many flew into the obstacle (closing speed
    above 0.1 m/s), and each collision's geometry in field order."""
    hits = sorted((o for o in outcomes if o.get("collision")), key=lambda o: int(o["index"]))
    geo = [dict(o["contact"], index=int(o["index"])) for o in hits if o.get("contact")]
    counts = {s: sum(1 for g in geo if g.get("sector") == s) for s in CONTACT_SECTORS}
    return {"collisions": len(hits), "described": len(geo), **counts,
            "flew_into": sum(1 for g in geo if (g.get("closing_mps") or 0.0) > 0.1), "flights": geo}


def summarize_variant(outcomes: list[dict[str, Any]], confidence: float = 0.95, n_worst: int = N_WORST) -> dict[str, Any]:
    """Rates and distributions of one variant's outcomes (deterministic given the outcomes)."""
    flown = [o for o in outcomes if not o.get("error")]
    n = len(flown)
    worst = sorted(outcomes, key=severity)[:n_worst]
    return {
        "flights": len(outcomes),
        "harness_errors": len(outcomes) - n,
        "collision": Rate.of(sum(1 for o in flown if o.get("collision")), n, confidence).as_dict(),
        "success": Rate.of(sum(1 for o in flown if o.get("success")), n, confidence).as_dict(),
        "goal": Rate.of(sum(1 for o in flown if o.get("goal_reached")), n, confidence).as_dict(),
        "time_to_goal_s": _dist([float(o["time_to_goal_s"]) for o in flown if o.get("time_to_goal_s") is not None]),
        "min_clearance_m": _dist([float(o["min_clearance_m"]) for o in flown if o.get("min_clearance_m") is not None]),
        "left_field": Rate.of(sum(1 for o in flown if o.get("left_field")), n, confidence).as_dict(),
        "path_ratio": _dist([float(o["path_ratio"]) for o in flown if o.get("path_ratio") is not None]),
        "contacts": contacts_of(flown),
        "worst": [
            {"index": o["index"], "seed": o["seed"], "collision": o.get("collision"), "goal_reached": o.get("goal_reached"),
             "min_clearance_m": _r(o.get("min_clearance_m")), "error": o.get("error"), "failures": o.get("failures", []),
             "folder": str(Path("flights") / o["group"] / f"{int(o['index']):04d}")}
            for o in worst
        ],
        "trajectories_digest": hashlib.sha256(
            "".join(str(o.get("trajectory_digest")) for o in sorted(outcomes, key=lambda o: o["index"])).encode()
        ).hexdigest(),
    }


def paired_against(outcomes: list[dict[str, Any]], variant: str, reference: str = VARIANT_AVOIDANCE) -> dict[str, Any]:
    """``variant`` against ``reference`` field by field, over the fields both flew without a harness
    error: collisions and goals of each, the discordant fields, and the exact McNemar p (two-sided)."""
    from scipy.stats import binomtest

    def by_index(group: str) -> dict[int, dict[str, Any]]:
        return {int(o["index"]): o for o in outcomes if o["group"] == group and not o.get("error")}

    ref, var = by_index(reference), by_index(variant)
    both = sorted(set(ref) & set(var))
    out: dict[str, Any] = {"reference": reference, "variant": variant, "fields": len(both)}
    for what in ("collision", "goal_reached"):
        r = [bool(ref[i].get(what)) for i in both]
        v = [bool(var[i].get(what)) for i in both]
        only_ref = [i for i, a, b in zip(both, r, v, strict=True) if a and not b]
        only_var = [i for i, a, b in zip(both, r, v, strict=True) if b and not a]
        k = len(only_ref) + len(only_var)
        p = 1.0 if k == 0 else float(binomtest(len(only_var), k, 0.5).pvalue)
        out[what] = {"reference": sum(r), "variant": sum(v), "only_reference": only_ref, "only_variant": only_var,
                     "exact_p": round(min(1.0, p), 6)}
    return out


def campaign_table(base: Scenario, cfg: CampaignConfig, fields: Sequence[FieldDraw],
                   outcomes: list[dict[str, Any]], variants: Sequence[str]) -> dict[str, Any]:
    return {
        "scenario": base.name,
        "campaign_seed": cfg.seed,
        "flights_per_variant": len(fields),
        "jitter": cfg.jitter.model_dump(mode="json"),
        "fields_digest": hashlib.sha256("".join(f.world_digest for f in fields).encode()).hexdigest(),
        "variants": {v: summarize_variant([o for o in outcomes if o["group"] == v], cfg.confidence, cfg.n_worst)
                     for v in variants},
        "paired": {v: paired_against(outcomes, v) for v in variants if v != VARIANT_AVOIDANCE},
    }


def run_campaign(
    base: Scenario,
    cfg: CampaignConfig,
    *,
    fly_fn: FlyFn | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> CampaignResult:
    """Draw the fields, fly every variant on them, write the table, figures and worst reports."""
    if cfg.flights < 1:
        raise CampaignError(f"--flights must be at least 1, got {cfg.flights}")
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    variants = [VARIANT_AVOIDANCE, *BASELINES] if cfg.baselines else [VARIANT_AVOIDANCE]
    variants += list(cfg.rigs) + list(cfg.stacks)
    if len(set(variants)) != len(variants):
        raise CampaignError(f"two campaign variants share a name: {variants}")
    # an earlier run's summary would describe flight folders this run rewrites (and look
    # complete if this one is stopped): gone before the first flight, written again at the end
    for name in SUMMARY_FILES:
        (out / name).unlink(missing_ok=True)
    t0 = time.monotonic()
    fields = draw_fields(base, cfg.flights, cfg.seed, cfg.jitter)
    jobs = build_jobs(fields, variants, out, cfg.stack_command, cfg.end_after_goal_s, cfg.rigs, cfg.stacks)
    outcomes = execute(jobs, workers=cfg.workers, scheduler=cfg.scheduler, fly_fn=fly_fn, on_done=on_done)
    wall = time.monotonic() - t0
    table = campaign_table(base, cfg, fields, outcomes, variants)
    walls = [float(o["wall_time_s"]) for o in outcomes if o.get("wall_time_s") is not None]
    timing = {
        "wall_time_s": round(wall, 3),
        "flights": len(outcomes),
        "flights_per_minute": round(60.0 * len(outcomes) / wall, 3) if wall > 0 else None,
        "workers": cfg.workers, "scheduler": cfg.scheduler,
        "flight_wall_s_median": _r(float(np.median(walls))) if walls else None,
        "machine": machine_info(),
    }
    from hil.campaign.report import write_campaign_outputs

    write_text_atomic(out / "outcomes.jsonl", "".join(json.dumps(o, default=str) + "\n" for o in outcomes))
    files = write_campaign_outputs(base, cfg, table, timing, outcomes, out)  # campaign.json last
    return CampaignResult(table=table, timing=timing, outcomes=outcomes, out_dir=out, files=files)
