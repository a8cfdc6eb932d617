"""write_report makes real, non-trivial figures, an HTML page and a JSON summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hil_report_world import forest, synthetic_flight
from matplotlib.image import imread

from hil.record import load_record
from hil.report import summarize, write_report


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("report")
    record = synthetic_flight(out)
    return record, write_report(record, forest(), out)


def _check_png(path: Path) -> np.ndarray:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 20_000
    img = imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 500
    assert float(img[..., :3].std()) > 0.05  # not a blank canvas
    return img


def test_figures_are_real_pngs(report) -> None:  # type: ignore[no-untyped-def]
    _, paths = report
    for p in paths.pngs:
        _check_png(p)


def test_trajectory_marks_the_collision_in_red(report) -> None:  # type: ignore[no-untyped-def]
    _, paths = report
    img = _check_png(paths.trajectory_png)[..., :3]
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    assert red.sum() > 50


def test_moving_and_3d_obstacles_plot(tmp_path: Path) -> None:
    from hil.report.plots import plot_trajectory
    from vehicle.worlds import generate_world

    record = synthetic_flight(tmp_path, collide=False)
    for name in ("moving", "obstacles3d"):
        _check_png(plot_trajectory(record, generate_world(name, seed=2), tmp_path / f"{name}.png"))


def test_trajectory_without_collision_has_no_red(tmp_path: Path) -> None:
    record = synthetic_flight(tmp_path, collide=False)
    paths = write_report(record, forest(), tmp_path)
    img = imread(paths.trajectory_png)[..., :3]
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    assert red.sum() < 5


def test_html_and_json(report) -> None:  # type: ignore[no-untyped-def]
    record, paths = report
    html = paths.index_html.read_text()
    for p in paths.pngs:
        assert f'src="{p.name}"' in html
    assert "tree_7" in html and "OFFBOARD" in html and "path length" in html
    data = json.loads(paths.summary_json.read_text())
    expected = summarize(record)
    assert data["path_length_m"] == pytest.approx(expected["path_length_m"])
    assert data["collision"] is True and data["time_to_goal_s"] == pytest.approx(expected["time_to_goal_s"])


def test_report_of_a_killed_flight_without_world(tmp_path: Path, report) -> None:  # type: ignore[no-untyped-def]
    import shutil

    record, _ = report
    src = tmp_path / "rec"
    synthetic_flight(src)
    shutil.rmtree(src / "bag")  # only the sidecar is left, and it lacks its closing lines
    side = src / "flight.jsonl"
    side.write_text("\n".join(side.read_text().splitlines()[:-2]) + "\n")
    killed = load_record(src)
    assert not killed.complete
    paths = write_report(killed, None, tmp_path / "report")
    assert "was not closed" in paths.index_html.read_text()
    for p in paths.pngs:
        _check_png(p)


def test_report_of_an_empty_record(tmp_path: Path) -> None:
    from hil.record import FlightRecorder

    record = FlightRecorder(tmp_path / "rec", images=False).close()
    paths = write_report(record, None, tmp_path / "report")
    assert json.loads(paths.summary_json.read_text())["path_length_m"] == 0.0
    assert all(p.exists() for p in paths.pngs)
