"""``--camera bag:PATH?left=..&right=..``: the stack reads real drones' bags itself."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hil" / "record"))
from hil_record_camera_bags import scene, write_camera_bag  # noqa: E402

from avoidance.camera.base import open_source  # noqa: E402
from avoidance.errors import CameraError, StreamEndedError  # noqa: E402


def _all(src):  # noqa: ANN001, ANN202
    out = []
    with pytest.raises(StreamEndedError):
        while True:
            out.append(src.read(0.1))
    return out


def test_jpeg_compressed_mcap_under_the_raw_topic_name(tmp_path):
    bag = write_camera_bag(tmp_path / "b", storage="mcap", compressed="jpeg", n=5,
                           left_topic="/camera/left/image_raw", right_topic="/camera/right/image_raw")
    src = open_source(f"bag:{bag}")
    sets = _all(src)
    src.close()
    assert [fs.seq for fs in sets] == [0, 1, 2, 3, 4]
    assert all(set(fs.rgb) == {0, 1} for fs in sets)
    got = sets[2].rgb[1].data.astype(float)
    assert got.shape == (120, 160, 3)
    assert np.abs(got - scene(1, 2, 160, 120)).mean() < 12.0


def test_mono8_with_topics_in_the_spec_is_replicated_to_three_channels(tmp_path):
    bag = write_camera_bag(tmp_path / "b", encoding="mono8", n=2)
    src = open_source(f"bag:{bag}?left=/stereo/left/image_raw&right=/stereo/right/image_raw")
    sets = _all(src)
    src.close()
    img = sets[0].rgb[0].data
    assert img.shape == (120, 160, 3)
    np.testing.assert_array_equal(img[..., 0], img[..., 2])


def test_topics_file_and_bad_names(tmp_path):
    bag = write_camera_bag(tmp_path / "b", n=1)
    f = tmp_path / "t.yaml"
    f.write_text("left: /stereo/left/image_raw\nright: /stereo/right/image_raw\n")
    src = open_source(f"bag:{bag}?topics={f}")
    assert len(_all(src)) == 1
    src.close()
    with pytest.raises(CameraError, match=r"left '/camera/left/image_raw'.*/stereo/left/image_raw"):
        open_source(f"bag:{bag}")
    with pytest.raises(CameraError, match=r"unknown option\(s\) \['lft'\]"):
        open_source(f"bag:{bag}?lft=/x")
