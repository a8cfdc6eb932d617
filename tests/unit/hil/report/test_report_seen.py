"""The report shows what the stack saw: strips before a collision and the least clearance,
a plain-JS time scrubber, the whole trajectory with the legend outside the map; and the page
opens in headless Chromium with no console errors and no remote requests."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hil_report_browser import (
    _chromium,
    _remote_hosts,
    check_page_in_chromium,
    console_messages,
    needs_chromium,
)
from hil_report_world import forest
from matplotlib.image import imread

from hil.frames_server import VIEW_DEPTH, VIEW_WEIGHTS, View
from hil.record import FlightRecord, FlightRecorder
from hil.report import write_report
from hil.report.frames import STRIP_FRAMES, moments, strip_times
from hil.report.plots import trajectory_limits


def seen_flight(out: Path, *, leave_field: bool = False) -> FlightRecord:
    """10 s along +x at 2 m, 10 Hz captures with cameras and the stack's view, a collision at
    7 s; ``leave_field`` swings the path 30 m north, far outside the 25 m forest."""
    rec = FlightRecorder(out, images=True)
    rng = np.random.default_rng(0)
    for k in range(501):
        t_ns = k * 20_000_000
        t = t_ns / 1e9
        x, y = -10.5 + 2.0 * t, (30.0 * math.sin(math.pi * t / 10.0) if leave_field else 0.3 * math.sin(t))
        rec.add_state(t_ns, truth_position_enu=[x, y, 2.0], truth_velocity_enu=[2.0, 0.0, 0.0],
                      truth_quat_xyzw=[0.0, 0.0, 0.0, 1.0], est_position_ned=[y, x + 10.5, -2.0],
                      est_velocity_ned=[0.0, 2.0, 0.0], est_yaw_ned_rad=math.pi / 2,
                      min_clearance_m=min(3.0, abs(t - 7.0)))
        if k % 5 == 0:
            seq = k // 5
            img = rng.integers(0, 255, size=(24, 32, 3), dtype=np.uint8)
            rec.add_images(t_ns, seq, left_rgb=img, right_rgb=img[:, ::-1].copy())
            near = np.full((12, 16), 10.0 - t, dtype=np.float32)
            for cam in (0, 1):
                rec.add_view(View(seq, t_ns, cam, VIEW_DEPTH, near))
                rec.add_view(View(seq, t_ns, cam, VIEW_WEIGHTS, np.exp(np.minimum(0.0, 3.5 - near))))
            rec.add_stack_value(t_ns, "p_coll", min(1.0, t / 7.0))
            rec.add_stack_value(t_ns, "psi_t", math.pi / 2)
            rec.add_stack_value(t_ns, "v_d", 2.0)
        if k == 350:
            rec.add_collision(t_ns, [x, y, 2.0], "tree_3")
    return rec.close({"scenario": "seen", "seed": 1, "start_enu": [-10.5, 0.0, 0.0], "goal_enu": [10.5, 0.0, 2.0],
                      "goal_radius_m": 1.0})


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("seen")
    rec = seen_flight(out)
    return out, rec, write_report(rec, forest(), out)


def test_strips_at_the_collision_and_the_least_clearance(report) -> None:  # type: ignore[no-untyped-def]
    out, rec, paths = report
    keys = [m.key for m in moments(rec)]
    assert keys == ["collision_1"]  # the least clearance is the collision's instant here
    assert [p.name for p in paths.strips] == ["strip_collision_1.png"]
    img = imread(paths.strips[0])
    assert img.shape[0] > 400 and img.shape[1] > 700 and float(img[..., :3].std()) > 0.1
    html = (out / "index.html").read_text()
    assert 'id="strip-collision_1"' in html and "collision 1 with tree_3 at 7.00 s" in html


def test_strip_times_cover_the_seconds_before_the_event():
    caps = [k * 100_000_000 for k in range(100)]
    got = strip_times(caps, 7_000_000_000)
    assert len(got) == STRIP_FRAMES and got[-1] == 7_000_000_000 and got[0] == 4_000_000_000
    assert got == sorted(got)
    assert strip_times(caps, -1) == []


def test_scrubber_tiles_and_data(report) -> None:  # type: ignore[no-untyped-def]
    out, rec, paths = report
    html = (out / "index.html").read_text()
    data = json.loads(re.search(r'<script id="frames-data" type="application/json">(.*?)</script>', html, re.S)[1])
    assert len(data["frames"]) == len(rec.frames) == 101
    f = data["frames"][70]
    assert f["t"] == pytest.approx(7.0) and f["p_coll"] == pytest.approx(1.0) and f["x"] == pytest.approx(3.5)
    assert (out / f["src"]).exists() and imread(out / f["src"]).shape[:2] == (288, 256)
    assert data["map"]["xmin"] < -10.5 and data["map"]["xmax"] > 10.5


def test_trajectory_shows_the_whole_path_even_off_the_field(tmp_path: Path) -> None:
    rec = seen_flight(tmp_path, leave_field=True)
    world = forest()
    lim = trajectory_limits(world, [rec.truth_position_enu[:, :2]])
    assert lim is not None and lim[3] >= 30.0 > float(world.bounds_max_enu_m[1])
    paths = write_report(rec, world, tmp_path)
    html = (tmp_path / "index.html").read_text()
    data = json.loads(re.search(r'<script id="frames-data" type="application/json">(.*?)</script>', html, re.S)[1])
    assert data["map"]["ymax"] >= 30.0  # the drawn axes hold the northmost point
    assert paths.trajectory_png.exists()


def test_legend_sits_outside_the_map(report) -> None:  # type: ignore[no-untyped-def]
    _, _, paths = report
    img = imread(paths.trajectory_png)[..., :3]
    h, w = img.shape[:2]
    from hil.report.plots import TRAJECTORY_AXES

    right_of_axes = img[:, int(w * (TRAJECTORY_AXES[0] + TRAJECTORY_AXES[2])) + 5 :]
    # the legend's text and markers are drawn right of the axes, where nothing else is
    assert float((right_of_axes < 0.5).mean()) > 0.002


@needs_chromium
def test_the_detector_catches_console_errors_and_remote_requests(tmp_path: Path) -> None:
    blank = tmp_path / "blank.html"
    blank.write_text("<!doctype html><html><body>x</body></html>")
    bad = tmp_path / "bad.html"
    bad.write_text('<html><body><img src="https://example.invalid/a.png"><script>nope();</script></body></html>')
    _, _ = _chromium(blank, tmp_path / "p", tmp_path / "n0.json")
    base = _remote_hosts(tmp_path / "n0.json")
    _, err = _chromium(bad, tmp_path / "p", tmp_path / "n1.json")
    assert "https://example.invalid" in _remote_hosts(tmp_path / "n1.json") - base
    assert any("nope is not defined" in m for m in console_messages(err))


@needs_chromium
def test_report_opens_in_headless_chromium_without_errors_or_network(report, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out, _, _ = report
    check_page_in_chromium(out / "index.html", tmp_path)


@needs_chromium
def test_a_missing_image_is_reported_broken_by_the_page(report, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out, _, _ = report
    page = out / "index_missing.html"
    page.write_text((out / "index.html").read_text().replace('src="strip_collision_1.png"', 'src="gone.png"'))
    dom, _ = _chromium(page, tmp_path / "p", tmp_path / "n.json")
    assert re.search(r'data-images="\d+ shown, 1 broken"', dom)
