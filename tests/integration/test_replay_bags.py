"""``hil replay`` on bags written independently of the harness (rosbags only), through the real
stack: it must reach cruise on a camera-only bag and answer the frames; a replay in which the
stack answers nothing must fail and say why."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "hil" / "record"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit" / "hil" / "report"))
from hil_record_camera_bags import write_camera_bag  # noqa: E402
from hil_report_browser import check_page_in_chromium, needs_chromium  # noqa: E402

from hil.cli import main  # noqa: E402
from hil.record.cameras import CameraTopics  # noqa: E402
from hil.replay import run_replay  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow]

BAGS = {
    "bgr8-sqlite3": dict(storage="sqlite3", encoding="bgr8"),
    "jpeg-compressed-mcap": dict(storage="mcap", compressed="jpeg",
                                 left_topic="/camera/left/image_raw", right_topic="/camera/right/image_raw"),
    "mono8-sqlite3": dict(storage="sqlite3", encoding="mono8"),
}


@pytest.mark.parametrize("kind", sorted(BAGS))
def test_independent_bag_replays_with_90_percent_answered(tmp_path, kind):
    opts = BAGS[kind]
    bag = write_camera_bag(tmp_path / kind, n=30, **opts)  # type: ignore[arg-type]
    topics = None if "left_topic" in opts else CameraTopics(left="/stereo/left/image_raw",
                                                              right="/stereo/right/image_raw")
    code = run_replay(bag, out=tmp_path / "out", topics=topics, quiet=True)
    out = json.loads((tmp_path / "out" / "replay.json").read_text())
    assert code == 0, out["reasons"]
    assert out["frames"] == 30 and out["harness_bag"] is False
    assert out["answered"] / out["frames"] >= 0.9, out
    assert out["answered_share"] >= 0.9
    # no recorded setpoints: the stack's commands are the report, one per answered frame
    assert out["recorded_setpoints"] == 0
    assert len(out["commands"]["t_s"]) == out["answered"]
    assert out["commands"]["t_s"] == sorted(out["commands"]["t_s"])
    assert 0.0 <= out["commands"]["t_s"][0] < 0.5 and out["commands"]["t_s"][-1] == pytest.approx(2.9)
    assert "p_coll" in out["commands"]["values"]
    assert (tmp_path / "out" / "commands.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "rig.yaml").exists()  # calibration from CameraInfo + /tf_static
    log = (tmp_path / "out" / "stack.log").read_text()
    assert "phase warmup -> fly" in log  # it reached cruise


NEVER_ANSWERS = """
import sys
from avoidance.camera.base import open_source
from avoidance.errors import StreamEndedError
src = open_source(sys.argv[sys.argv.index("--camera") + 1])
try:
    while True:
        fs = src.read(1.0)
        if fs is not None:
            src.ack(fs, False)
except StreamEndedError:
    pass
"""


def test_a_replay_the_stack_never_answered_fails_and_says_why(tmp_path, capsys):
    bag = write_camera_bag(tmp_path / "b", n=12)
    fake = tmp_path / "fake_stack.py"
    fake.write_text(NEVER_ANSWERS)
    code = main(["replay", str(bag), "--left-topic", "/stereo/left/image_raw", "--right-topic",
                 "/stereo/right/image_raw", "--out", str(tmp_path / "out"),
                 "--stack-command", f"{sys.executable} {fake}"])
    out = json.loads((tmp_path / "out" / "replay.json").read_text())
    printed = capsys.readouterr().out
    assert code == 1 and out["passed"] is False and out["answered"] == 0
    assert "answered 0 of the frame sets from its first answer on (12; 0 %" in printed
    assert "fewer than the 90 % required" in printed
    assert "FAIL" in printed


def test_wrong_topic_names_exit_2_listing_the_bags_image_topics(tmp_path, capsys):
    bag = write_camera_bag(tmp_path / "b", n=2)
    code = main(["replay", str(bag), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert "/camera/left/image_raw" in err and "/stereo/left/image_raw (Image)" in err


def test_missing_calibration_exit_2_naming_what_is_missing(tmp_path, capsys):
    bag = write_camera_bag(tmp_path / "b", n=2, with_tf=False)
    code = main(["replay", str(bag), "--left-topic", "/stereo/left/image_raw", "--right-topic",
                 "/stereo/right/image_raw", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "no /tf_static" in err and "--calibration" in err


def test_a_forest_flight_replays_bit_exact(hil_fly, tmp_path):
    """Obstacles make the command depend on everything the stack reads (pose, tilt, modes):
    the tlog's packets give it exactly what it had in flight."""
    res = hil_fly("forest_25x25", seed=3, mono="oracle", record_images=True, overrides={"duration_s": 12.0})
    code = run_replay(res.out_dir, out=tmp_path / "replay", quiet=True)
    out = json.loads((tmp_path / "replay" / "replay.json").read_text())
    assert code == 0, out["reasons"]
    assert out["matched"] == res.summary["setpoints"] > 40 and out["missing"] == 0
    assert out["max_velocity_diff_mps"] == 0.0 and out["max_yaw_diff_deg"] == 0.0


def test_no_such_bag_is_bad_input(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nothing")]) == 2
    assert "no such bag" in capsys.readouterr().err


@needs_chromium
def test_replay_report_shows_what_the_stack_saw_of_a_real_bag(tmp_path):
    import yaml

    bag = write_camera_bag(tmp_path / "b", storage="mcap", compressed="jpeg", n=20,
                           left_topic="/camera/left/image_raw", right_topic="/camera/right/image_raw")
    out = tmp_path / "out"
    assert run_replay(bag, out=out, report=True, quiet=True) == 0
    assert run_replay(bag, out=out, report=True, quiet=True) == 0  # a second run replaces the first's record
    info = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: int(t["message_count"]) for t in info["topics_with_message_count"]}
    answered = json.loads((out / "replay.json").read_text())["answered"]
    assert counts["/camera/left/image_raw"] == 20
    assert answered - 12 <= counts["/stack/view/left/depth"] <= answered  # each frame it flew on
    assert counts["/stack/view/right/weights"] == counts["/stack/view/left/depth"]
    assert len(list((out / "frames").glob("*.jpg"))) == 20
    (tmp_path / "browser").mkdir()
    check_page_in_chromium(out / "index.html", tmp_path / "browser")
