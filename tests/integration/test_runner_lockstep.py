"""Closed-loop flights through every layer: determinism, determinism under load, and the
subprocess lifecycle when the stack is killed or hangs mid-flight."""

from __future__ import annotations

import multiprocessing as mp
import socket
import time

import psutil
import pytest

from hil.checks import check_collision, check_failsafe

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SHORT_FOREST = {"duration_s": 9.0}


def _spin(stop_at: float) -> None:
    x = 0
    while time.monotonic() < stop_at:
        x += 1


def test_same_seed_same_digest_even_under_load(hil_fly):
    a = hil_fly("forest_25x25", seed=4, overrides=SHORT_FOREST)
    b = hil_fly("forest_25x25", seed=4, overrides=SHORT_FOREST)
    assert a.summary["error"] is None and a.summary["frames_answered"] > 20
    assert a.summary["trajectory_digest"] == b.summary["trajectory_digest"]
    # both cores busy with another process while flying: still the same flight
    ctx = mp.get_context("spawn")
    stop_at = time.monotonic() + 120
    hogs = [ctx.Process(target=_spin, args=(stop_at,), daemon=True) for _ in range(2)]
    for h in hogs:
        h.start()
    try:
        c = hil_fly("forest_25x25", seed=4, overrides=SHORT_FOREST)
    finally:
        for h in hogs:
            h.terminate()
            h.join()
    assert c.summary["trajectory_digest"] == a.summary["trajectory_digest"]
    other = hil_fly("forest_25x25", seed=5, overrides=SHORT_FOREST)
    assert other.summary["trajectory_digest"] != a.summary["trajectory_digest"]


def _stack_processes(marker: str) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["cmdline"]):
        cmd = " ".join(p.info["cmdline"] or [])
        if "avoidance" in cmd and marker in cmd:
            out.append(p)
    return out


def _port_free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@pytest.mark.parametrize("fault", ["kill_stack", "hang_stack"])
def test_stack_lost_mid_flight_failsafe_lands_and_nothing_is_left(hil_fly, fault):
    overrides = {
        "duration_s": 30.0,
        "faults": [{"at_s": 6.0, "kind": fault, "target": "stack"}],
        "pass_criteria": {"no_collision": True, "expect_failsafe": True},
    }
    res = hil_fly("open_field", overrides=overrides, frame_timeout_s=3.0)
    rec = res.record
    kinds = [e.kind for e in rec.events]
    assert "fault" in kinds
    assert check_failsafe(rec, within_s=2.0) == []
    assert check_collision(rec) == []
    # no orphan stack process, no held port
    port = res.summary["stack_command"].split("tcp://127.0.0.1:")[1].split()[0]
    assert _stack_processes(f"tcp://127.0.0.1:{port}") == []
    assert _port_free(socket.SOCK_STREAM, int(port))
    udp = int(res.summary["stack_command"].split("udpin:127.0.0.1:")[1].split()[0])
    assert _port_free(socket.SOCK_DGRAM, udp)


def test_replay_of_a_recorded_flight_gives_the_recorded_commands(hil_fly, tmp_path):
    import json

    from hil.replay import run_replay

    res = hil_fly("open_field", mono="oracle", record_images=True, overrides={"duration_s": 12.0})
    assert res.record.image_counts.get("left_rgb", 0) > 50
    assert res.record.image_counts.get("left_depth", 0) > 50  # oracle flights record depth for replay
    code = run_replay(res.out_dir, out=tmp_path / "replay", quiet=True)
    out = json.loads((tmp_path / "replay" / "replay.json").read_text())
    assert code == 0, out
    assert out["matched"] > 50 and out["missing"] == 0
    assert out["max_velocity_diff_mps"] < 1e-6


def test_a_campaign_flight_ends_once_its_outcome_is_decided(tmp_path):
    """``end_after_goal_s`` (campaigns) ends the flight that long after the goal instead of
    flying on through the landing; without it (``hil fly``) the mission runs to the end."""
    from hil.runner import FlightOptions, fly
    from hil.scenario import load_scenario

    sc = load_scenario("open_field")
    res = fly(sc, FlightOptions(out_dir=tmp_path / "early", mono="oracle", record_images=False, end_after_goal_s=1.0))
    s = res.summary
    assert s["error"] is None and s["goal_reached"] and not s["collision"]
    assert 1.0 < s["sim_time_s"] - s["time_to_goal_s"] <= 1.1
    assert [e for e in res.record.events if e.kind == "end"]
    full = fly(sc, FlightOptions(out_dir=tmp_path / "full", mono="oracle", record_images=False))
    # the full mission lands first: it runs on past the goal by more than the descent alone takes
    assert full.summary["sim_time_s"] - full.summary["time_to_goal_s"] > 3.0
    assert full.summary["time_to_goal_s"] == s["time_to_goal_s"]
