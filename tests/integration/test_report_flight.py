"""A real flight's report and bag: the stack's view is in the bag as standard topics (and every
topic the shipped Foxglove layout names is there), the strips and the scrubber are built from
it, and the page opens in headless Chromium with no console errors and no network."""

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

    out = tmp_path_factory.mktemp("flight") / "moving"
    res = fly(load_scenario("moving_obstacle"), FlightOptions(out_dir=out, mono="oracle", duration_s=12.0,
                                                               record_images=True))
    assert res.summary["error"] is None and res.record is not None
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
            assert 0.5 * answered < n <= answered  # every frame of the cruise, none of the climb
    missing = _layout_topics() - set(topics)
    assert not missing, f"the Foxglove layout names topics the bag does not have: {sorted(missing)}"


def test_report_has_strips_and_scrubber_from_the_bag(flight) -> None:  # type: ignore[no-untyped-def]
    out = flight.out_dir
    html = (out / "index.html").read_text()
    assert 'id="strip-least_clearance"' in html
    assert (out / "strip_least_clearance.png").stat().st_size > 50_000
    n_tiles = len(list((out / "frames").glob("*.jpg")))
    assert n_tiles == len(flight.record.frames)


@needs_chromium
def test_flight_report_opens_in_headless_chromium(flight, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    check_page_in_chromium(flight.out_dir / "index.html", tmp_path)
