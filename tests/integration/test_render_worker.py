"""The render worker (hil/runner/render_worker.py): frame sets rendered in a second process are
the harness's own renders byte for byte, a flight with it is the same flight at 160x120 and
320x240, and a worker that fails leaves the flight flying on with the harness's own render."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from hil.runner import FlightOptions, fly
from hil.runner import render_worker as rw
from hil.runner.render_worker import RenderWorker, RenderWorkerError
from hil.scenario import load_scenario, scenario_from_dict, world_spec
from vehicle.sim import SimConfig, Simulation
from vehicle.worlds import generate_world

pytestmark = [pytest.mark.integration]


def _sim(scenario: str, seed: int) -> tuple[SimConfig, object, Simulation]:
    sc = load_scenario(scenario)
    world = generate_world(world_spec(sc.world), seed=seed)
    cfg = SimConfig.model_validate({"quad": sc.quad, "rig": sc.rig.sim_config()})
    return cfg, world, Simulation(cfg, world, seed=seed)


@pytest.mark.parametrize("scenario", ["moving_obstacle", "forest_25x25_flight_rig", "obstacle_3d"])
def test_worker_images_equal_the_harness_images(scenario):
    """Every rig preset the scenarios fly (sim, the paper's 110° flight rig with its lens),
    moving obstacles at their positions of the moment, tilted poses: byte-identical images,
    both cameras rendered in the same order in both processes."""
    cfg, world, sim = _sim(scenario, seed=7)
    rng = np.random.default_rng(7)
    (x0, y0), (x1, y1) = world.bounds_min_enu_m, world.bounds_max_enu_m
    worker = RenderWorker.start(cfg, world, 7)
    try:
        worker.wait_ready()
        for _ in range(8):
            sim.step(int(rng.integers(1, 60)))  # moving obstacles walk on
            pos = [float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), float(rng.uniform(0.5, 3.0))]
            rpy = [float(rng.uniform(-0.4, 0.4)), float(rng.uniform(-0.4, 0.4)), float(rng.uniform(-math.pi, math.pi))]
            sim.reset_pose(pos, p.getQuaternionFromEuler(rpy))
            worker.request(sim)
            got = worker.result()
            ref = sim.rig.render(sim)
            for (rgb, depth), cam in zip([got[:2], got[2:]], (ref.left, ref.right), strict=True):
                assert rgb.dtype == cam.rgb.dtype and depth.dtype == cam.depth.dtype
                assert np.array_equal(rgb, cam.rgb), f"{scenario}: rgb differs at {pos} {rpy}"
                assert np.array_equal(depth, cam.depth), f"{scenario}: depth differs at {pos} {rpy}"
        worker.request(sim, depth=False)
        l_rgb, l_depth, r_rgb, r_depth = worker.result()
        assert l_depth is None and r_depth is None and l_rgb.shape == r_rgb.shape
    finally:
        worker.close()
        sim.close()


def test_worker_that_died_is_a_clear_error():
    cfg, world, sim = _sim("forest_25x25", seed=1)
    worker = RenderWorker.start(cfg, world, 1)
    try:
        worker.wait_ready()
        worker._proc.kill()
        worker._proc.wait()
        with pytest.raises(RenderWorkerError, match="exit code"):
            worker.request(sim)
            worker.result()
    finally:
        worker.close()
        sim.close()


def test_worker_that_cannot_build_the_scene_says_why():
    class BadConfig:
        def model_dump(self) -> dict[str, object]:
            return {"physics_rate_hz": -5}

    _cfg, world, sim = _sim("forest_25x25", seed=1)
    sim.close()
    worker = RenderWorker.start(BadConfig(), world, 1)
    try:
        with pytest.raises(RenderWorkerError, match="cannot build the scene"):
            worker.wait_ready()
    finally:
        worker.close()


def _short(name: str, duration_s: float):
    base = load_scenario(name)
    return scenario_from_dict({**base.model_dump(), "duration_s": duration_s})


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "mono", "duration_s"),
                         [("moving_obstacle", "oracle", 6.0), ("forest_25x25_320", "cnn", 12.0)])
def test_flight_with_the_worker_is_the_same_flight(tmp_path: Path, scenario: str, mono: str, duration_s: float):
    """Oracle depth (the depth images come from the worker too) with moving obstacles, and the
    CNN at 320x240 (where auto turns the worker on), images recorded: the same trajectory, the
    same frames answered, the same images in the record."""
    sc = _short(scenario, duration_s)
    serial = fly(sc, FlightOptions(out_dir=tmp_path / "serial", seed=3, mono=mono, record_images=True))
    par = fly(sc, FlightOptions(out_dir=tmp_path / "par", seed=3, mono=mono, record_images=True,
                                parallel_render=True))
    assert serial.summary["error"] is None and serial.summary["frames_answered"] > 30
    assert par.summary["error"] is None
    assert par.summary["trajectory_digest"] == serial.summary["trajectory_digest"]
    assert par.summary["frames_answered"] == serial.summary["frames_answered"]
    assert not any(kind == "render_worker" for _t, kind, _x in _events(par))
    assert _image_digest(par.out_dir) == _image_digest(serial.out_dir)


@pytest.mark.slow
def test_flight_goes_on_when_the_worker_dies(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A worker killed mid-flight: one frame set is lost, the harness renders from then on,
    the flight flies to its end and its events say what happened."""
    sc = _short("moving_obstacle", 6.0)
    serial = fly(sc, FlightOptions(out_dir=tmp_path / "serial", seed=3, mono="oracle", record_images=False))

    calls = [0]
    real_result = rw.RenderWorker.result

    def dying_result(self: RenderWorker, timeout_s: float = rw.FRAME_TIMEOUT_S):
        calls[0] += 1
        if calls[0] == 5:
            self._proc.kill()
            self._proc.wait()
        return real_result(self, timeout_s)

    monkeypatch.setattr(rw.RenderWorker, "result", dying_result)
    broken = fly(sc, FlightOptions(out_dir=tmp_path / "broken", seed=3, mono="oracle", record_images=False,
                                   parallel_render=True))
    assert broken.summary["error"] is None
    assert broken.summary["sim_time_s"] == serial.summary["sim_time_s"]
    assert broken.summary["frames_dropped"] == serial.summary["frames_dropped"] + 1
    assert broken.summary["frames_answered"] >= serial.summary["frames_answered"] - 2
    texts = [x for _t, kind, x in _events(broken) if kind == "render_worker"]
    assert len(texts) == 1 and "rendering in the harness from now on" in texts[0] and "is lost" in texts[0]
    assert calls[0] == 5  # after the failure the worker is not asked again


def _image_digest(out_dir: Path) -> str:
    """A digest of every camera image message in the flight's bag (topic, time, bytes), in order."""
    import hashlib

    from rosbags.highlevel import AnyReader

    items = []
    with AnyReader([out_dir / "bag"]) as reader:
        conns = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/Image"]
        for conn, t, raw in reader.messages(connections=conns):
            items.append((t, conn.topic, bytes(raw)))
    assert len(items) > 20
    h = hashlib.sha256()
    for t, topic, raw in sorted(items):
        h.update(f"{t} {topic}".encode())
        h.update(raw)
    return h.hexdigest()


def _events(res) -> list[tuple[int, str, str]]:
    import json

    out = []
    for line in (res.out_dir / "flight.jsonl").read_text().splitlines():
        d = json.loads(line)
        if d.get("k") == "event":
            out.append((int(d["t"]), str(d["kind"]), str(d["text"])))
    return out


@pytest.mark.slow
def test_same_flight_with_faults_and_dropped_frames(tmp_path: Path):
    """A latency longer than the frame period (frame sets dropped unsent) and camera faults (the
    injector sees the captures in the same order): the same flight, events and record as
    without the worker. Then the stack killed mid-flight while the worker renders: the flight
    ends cleanly, and no worker process is left."""
    import psutil

    base = load_scenario("forest_25x25")
    faults = [
        {"at_s": 3.0, "duration_s": 2.0, "kind": "intermittent", "target": "right", "drop_rate": 0.5},
        {"at_s": 4.0, "duration_s": 1.0, "kind": "garbage", "target": "left"},
    ]
    sc = scenario_from_dict({**base.model_dump(), "duration_s": 8.0, "latency_ms": 250.0, "faults": faults})
    runs = [fly(sc, FlightOptions(out_dir=tmp_path / name, seed=2, mono="oracle", record_images=True,
                                  parallel_render=par))
            for name, par in (("serial", False), ("par", True))]
    serial, par = (r.summary for r in runs)
    assert serial["error"] is None and serial["frames_dropped"] > 5 and serial["frames_answered"] > 10
    for key in ("trajectory_digest", "frames_sent", "frames_answered", "frames_dropped", "frames_skipped",
                "sim_time_s", "error"):
        assert par[key] == serial[key], key
    ev = [[e for e in _events(r) if e[1] not in ("render_worker", "stack_ready")] for r in runs]
    assert ev[0] == ev[1] and any(kind == "fault" for _t, kind, _x in ev[0])
    assert _image_digest(runs[1].out_dir) == _image_digest(runs[0].out_dir)

    killed = scenario_from_dict({**base.model_dump(), "duration_s": 6.0,
                                 "faults": [{"at_s": 4.0, "kind": "kill_stack", "target": "stack"}]})
    res = fly(killed, FlightOptions(out_dir=tmp_path / "killed", seed=2, mono="oracle", record_images=False,
                                    parallel_render=True))
    assert res.summary["error"] is None and res.summary["stack_exit_code"] not in (None, 0)
    me = psutil.Process()
    assert not [c for c in me.children(recursive=True) if "render_worker" in " ".join(c.cmdline())]
