"""Reading the cameras of bags written independently of the harness (hil.record.cameras)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hil_record_camera_bags import EPOCH_NS, TS, camera_info, scene, tf_left_right, write_camera_bag
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.calibration import RigCalibration
from hil.record import RecordError
from hil.record.cameras import (
    CameraBag,
    CameraTopics,
    camera_topics,
    decode_camera_msg,
    load_camera_topics,
    pair_frames,
    static_transform,
)

STEREO = CameraTopics(left="/stereo/left/image_raw", right="/stereo/right/image_raw")


@pytest.mark.parametrize(
    ("storage", "encoding", "compressed"),
    [("sqlite3", "bgr8", None), ("sqlite3", "rgb8", None), ("mcap", "mono8", None), ("mcap", "", "png")],
)
def test_raw_and_lossless_images_come_back_as_the_rgb_that_was_written(tmp_path, storage, encoding, compressed):
    bag = write_camera_bag(tmp_path / "b", storage=storage, encoding=encoding, compressed=compressed, n=4)
    with CameraBag(bag, STEREO) as cams:
        frames = list(cams.frames(20_000_000))
    assert [f[0] for f in frames] == [0, 1, 2, 3]
    for k, (_seq, t, rgb, dep) in enumerate(frames):
        assert t == EPOCH_NS + 50_000_000 + k * 100_000_000  # the left stamp opens the set
        assert set(rgb) == {0, 1} and dep == {}
        for cam in (0, 1):
            want = scene(cam, k, 160, 120)
            if encoding == "mono8":
                grey = cv2.cvtColor(want, cv2.COLOR_RGB2GRAY)
                want = np.repeat(grey[:, :, None], 3, axis=2)
            assert rgb[cam].dtype == np.uint8 and rgb[cam].shape == (120, 160, 3)
            np.testing.assert_array_equal(rgb[cam], want)


def test_jpeg_on_the_compressed_topic_is_found_under_the_raw_name_and_decoded_in_rgb_order(tmp_path):
    bag = write_camera_bag(tmp_path / "b", storage="mcap", compressed="jpeg", n=3,
                           left_topic="/camera/left/image_raw", right_topic="/camera/right/image_raw")
    with CameraBag(bag, CameraTopics()) as cams:
        assert set(cams.resolved) == {"/camera/left/image_raw/compressed", "/camera/right/image_raw/compressed"}
        frames = list(cams.frames(20_000_000))
    assert len(frames) == 3
    got, want = frames[1][2][0].astype(float), scene(0, 1, 160, 120).astype(float)
    assert np.abs(got - want).mean() < 12.0  # JPEG loss of a noisy texture, not a channel swap
    swapped = want[:, :, ::-1]
    assert np.abs(got - want).mean() < 0.5 * np.abs(got - swapped).mean()


def test_unknown_topic_names_list_the_bags_image_topics(tmp_path):
    bag = write_camera_bag(tmp_path / "b", n=1)
    with pytest.raises(RecordError) as err:
        CameraBag(bag, CameraTopics(left="/cam0/image", right="/stereo/right/image_raw"))
    msg = str(err.value)
    assert "left camera '/cam0/image'" in msg and "right camera" not in msg
    assert "/stereo/left/image_raw (Image)" in msg and "/stereo/right/image_raw (Image)" in msg


def test_a_non_image_topic_is_named_as_such(tmp_path):
    bag = write_camera_bag(tmp_path / "b", n=1)
    with pytest.raises(RecordError, match=r"'/stereo/left/camera_info' \(is sensor_msgs/msg/CameraInfo"):
        CameraBag(bag, STEREO.model_copy(update={"left": "/stereo/left/camera_info"}))


def test_topics_file_and_flags(tmp_path):
    f = tmp_path / "topics.yaml"
    f.write_text("left: /a/image\nright: /b/image\nleft_info: /a/info\n")
    t = camera_topics(right="/flag/right", topics_file=f)
    assert t is not None and (t.left, t.right, t.left_info) == ("/a/image", "/flag/right", "/a/info")
    assert camera_topics() is None
    f.write_text("left: /a\nrigth: /b\n")
    with pytest.raises(RecordError, match=r"topics.yaml: key 'rigth'"):
        load_camera_topics(f)


def test_undecodable_compressed_image_is_an_error_naming_the_topic():
    msg = TS.types["sensor_msgs/msg/CompressedImage"](
        header=TS.types["std_msgs/msg/Header"](stamp=TS.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                                 frame_id="x"),
        format="jpeg", data=np.frombuffer(b"not a jpeg at all", dtype=np.uint8),
    )
    with pytest.raises(RecordError, match="/cam/compressed at 1 ns: CompressedImage"):
        decode_camera_msg(msg, "sensor_msgs/msg/CompressedImage", "/cam/compressed at 1 ns")


def test_calibration_from_camera_info_and_tf_static_is_the_rig_that_was_described(tmp_path):
    bag = write_camera_bag(tmp_path / "b", n=2)
    with CameraBag(bag, STEREO) as cams:
        rig = cams.calibration()
    want = RigCalibration.symmetric(160, 120, hfov_deg=82.0, yaw_deg=15.0, baseline_m=0.12)
    got = RigCalibration.model_validate(rig)  # the stack's own loader accepts it
    for cam in ("left", "right"):
        np.testing.assert_allclose(got.cameras[cam].T_body_camera.array(), want.cameras[cam].T_body_camera.array(),
                                   atol=1e-9)
        np.testing.assert_allclose(got.cameras[cam].K, want.cameras[cam].K)
        assert got.cameras[cam].hfov_deg == pytest.approx(82.0)


@pytest.mark.parametrize(("with_info", "with_tf", "what"), [
    (False, True, "left CameraInfo '/stereo/left/camera_info' and right CameraInfo"),
    (True, False, "no /tf_static in the bag"),
])
def test_missing_calibration_says_which_part_is_missing(tmp_path, with_info, with_tf, what):
    bag = write_camera_bag(tmp_path / "b", n=1, with_info=with_info, with_tf=with_tf)
    with CameraBag(bag, STEREO) as cams, pytest.raises(RecordError, match="--calibration") as err:
        cams.calibration()
    assert what in str(err.value)


@pytest.mark.property
@settings(max_examples=40, deadline=None)
@given(yaw=st.floats(0.0, 40.0), baseline=st.floats(0.02, 0.5), hfov=st.floats(40.0, 120.0))
def test_calibration_round_trip_for_any_symmetric_rig(yaw, baseline, hfov):
    from hil.record.cameras import rig_from_camera_info

    tf = tf_left_right(0, "l", "r", yaw, baseline).transforms
    t_lr = static_transform(list(tf), "l", "r")
    assert t_lr is not None
    rig = RigCalibration.model_validate(rig_from_camera_info(
        {"left": camera_info(0, "l", 160, 120, hfov), "right": camera_info(0, "r", 160, 120, hfov)}, t_lr))
    want = RigCalibration.symmetric(160, 120, hfov_deg=hfov, yaw_deg=yaw, baseline_m=baseline)
    for cam in ("left", "right"):
        np.testing.assert_allclose(rig.cameras[cam].T_body_camera.array(), want.cameras[cam].T_body_camera.array(),
                                   atol=1e-9)
    assert rig.cameras["left"].hfov_deg == pytest.approx(hfov)


def test_static_transform_walks_the_tree_both_ways():
    base = "base_link"
    tf_l = tf_left_right(0, base, "l", 10.0, 0.1).transforms[0]
    tf_r = tf_left_right(0, base, "r", -10.0, 0.1).transforms[0]
    t_lr = static_transform([tf_l, tf_r], "l", "r")
    assert t_lr is not None
    ang = math.degrees(math.atan2(t_lr[0, 2], t_lr[2, 2]))
    assert ang == pytest.approx(-40.0)  # r is 2·(−10°) about y from base, l is 2·10°
    assert static_transform([tf_l], "l", "r") is None


@pytest.mark.property
@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 30), skew=st.integers(0, 19_000_000), drop=st.sets(st.integers(0, 59), max_size=10),
)
def test_pairing_puts_each_left_right_pair_in_one_set_in_order(n, skew, drop):
    period = 100_000_000
    imgs = []
    for k in range(n):
        for cam in (0, 1):
            if 2 * k + cam in drop:
                continue
            imgs.append((k * period + cam * skew, cam, "rgb", np.full((1, 1, 3), k, dtype=np.uint8)))
    sets = list(pair_frames(iter(imgs), 20_000_000))
    assert [s[0] for s in sets] == list(range(len(sets)))
    kept = {k for k in range(n) if 2 * k not in drop or 2 * k + 1 not in drop}
    assert len(sets) == len(kept)
    for (_seq, t, rgb, _d), k in zip(sets, sorted(kept), strict=True):
        assert t in (k * period, k * period + skew)
        assert {int(a[0, 0, 0]) for a in rgb.values()} == {k}
        assert set(rgb) == {c for c in (0, 1) if 2 * k + c not in drop}


def test_camera_only_bag_has_no_setpoints_of_its_own(tmp_path: Path):
    from hil.record import load_record

    bag = write_camera_bag(tmp_path / "b", n=2)
    rec = load_record(bag)
    assert len(rec.commands) == 0 and len(rec.t_ns) == 0


def test_an_unknown_lens_model_is_named():
    from hil.record.cameras import rig_from_camera_info

    bad = camera_info(0, "l", 160, 120, 82.0)
    bad = type(bad)(**{**{f: getattr(bad, f) for f in bad.__dataclass_fields__ if f != "__msgtype__"},
                       "distortion_model": "kannala_brandt_9"})
    t_lr = static_transform(list(tf_left_right(0, "l", "r", 15.0, 0.12).transforms), "l", "r")
    assert t_lr is not None
    with pytest.raises(RecordError, match="left camera: distortion model 'kannala_brandt_9'"):
        rig_from_camera_info({"left": bad, "right": camera_info(0, "r", 160, 120, 82.0)}, t_lr)
