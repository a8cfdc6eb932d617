"""A real flight that collides (moving_obstacle, a walker hits the vehicle):
the stack's view is in the bag as standard topics (and every topic the shipped Foxglove layout
names is there), the collision strip and the scrubber are built from it, the trajectory holds
the whole path, and the page opens in headless Chromium with no console errors and no network."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "hil" / "report"))
from hil_report_browser import check_page_in_chromium, needs_chromium  # noqa: E402

from hil.report import write_report  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow]

COLLIDING_SEEDS = (1, 3, 4, 5)
LAYOUT = Path(__file__).resolve().parents[2] / "fixtures" / "foxglove" / "flight.json"


def _layout_topics() -> set[str]:
    text = LAYOUT.read_text()
    topics = set(re.findall(r'"(?:imageTopic|topicPath)": "([^"]+)"', text))
    topics |= {v.rsplit(".", 1)[0] for v in re.findall(r'"value": "([^"]+)"', text)}
    topics |= set(json.loads(text)["configById"]["3D!world"]["topics"])
    return topics


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    from hil.runner import FlightOptions, fly
    from hil.scenario import load_scenario

    # walkers hit the vehicle in most fields (seed 1 at 5.6 s when written); the next seeds
    # keep the test meaningful if a change of the stack avoids that one
    for seed in COLLIDING_SEEDS:
        out = tmp_path_factory.mktemp("flight") / f"moving{seed}"
        res = fly(load_scenario("moving_obstacle"), FlightOptions(out_dir=out, seed=seed, mono="oracle",
                                                                   duration_s=12.0, record_images=True))
        assert res.summary["error"] is None and res.record is not None
        if res.summary["collision"]:
            break
    else:
        pytest.fail(f"no moving_obstacle flight of seeds {COLLIDING_SEEDS} collided: choose seeds that do")
    write_report(res.record, res.world, out)
    return res


def _bag_topics(bag: Path) -> dict[str, tuple[str, int]]:
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], int(t["message_count"]))
            for t in info["topics_with_message_count"]}


def test_the_stacks_view_is_in_the_bag_as_images(flight) -> None:  # type: ignore[no-untyped-def]
    topics = _bag_topics(flight.out_dir / "bag")
    answered = flight.summary["frames_answered"]
    for cam in ("left", "right"):
        for kind in ("depth", "weights"):
            typ, n = topics[f"/stack/view/{cam}/{kind}"]
            assert typ == "sensor_msgs/msg/Image"
            # every frame it flew on; the warm-up's answers (1 s, 10 frames) carry no view
            assert answered - 12 <= n <= answered
    missing = _layout_topics() - set(topics)
    assert not missing, f"the Foxglove layout names topics the bag does not have: {sorted(missing)}"


def test_report_has_strips_and_scrubber_from_the_bag(flight) -> None:  # type: ignore[no-untyped-def]
    out = flight.out_dir
    html = (out / "index.html").read_text()
    assert 'id="strip-collision_1"' in html
    assert (out / "strip_collision_1.png").stat().st_size > 50_000
    n_tiles = len(list((out / "frames").glob("*.jpg")))
    assert n_tiles == len(flight.record.frames)


def test_trajectory_axes_hold_the_whole_path(flight) -> None:  # type: ignore[no-untyped-def]
    html = (flight.out_dir / "index.html").read_text()
    data = json.loads(re.search(r'<script id="frames-data" type="application/json">(.*?)</script>', html, re.S)[1])
    p = flight.record.truth_position_enu
    m = data["map"]
    assert m["xmin"] <= p[:, 0].min() and p[:, 0].max() <= m["xmax"]
    assert m["ymin"] <= p[:, 1].min() and p[:, 1].max() <= m["ymax"]


@needs_chromium
def test_flight_report_opens_in_headless_chromium(flight, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    dom = check_page_in_chromium(flight.out_dir / "index.html", tmp_path)
    assert 'src="strip_collision_1.png"' in dom and 'src="trajectory.png"' in dom
