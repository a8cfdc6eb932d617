"""The stack's view (refined depth, superpixel weights) is written as standard sensor_msgs/Image
32FC1 topics beside the cameras, so Foxglove shows it."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from hil.frames_server import VIEW_DEPTH, VIEW_WEIGHTS, View
from hil.record import FlightRecorder, RecordError
from hil.record import topics as tp


def test_views_are_32fc1_images_on_their_topics(tmp_path):
    rec = FlightRecorder(tmp_path, images=True)
    d = np.linspace(0.5, 20.0, 12, dtype=np.float32).reshape(3, 4)
    rec.add_view(View(3, 300_000_000, 0, VIEW_DEPTH, d))
    rec.add_view(View(3, 300_000_000, 1, VIEW_WEIGHTS, d / 20))
    rec.close({})
    with AnyReader([tmp_path / "bag"], default_typestore=tp.TYPESTORE) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns["/stack/view/left/depth"].msgtype == "sensor_msgs/msg/Image"
        assert "/stack/view/right/weights" in conns
        msgs = {c.topic: (t, r.deserialize(raw, c.msgtype))
                for c, t, raw in r.messages(connections=[conns["/stack/view/left/depth"],
                                                         conns["/stack/view/right/weights"]])}
    t, m = msgs["/stack/view/left/depth"]
    assert t == 300_000_000 and tp.stamp_ns(m.header) == 300_000_000
    assert m.encoding == "32FC1" and m.header.frame_id == "camera_left_optical"
    np.testing.assert_array_equal(tp.decode_image(m), d)
    np.testing.assert_array_equal(tp.decode_image(msgs["/stack/view/right/weights"][1]), d / 20)


def test_a_bad_view_is_refused_with_what_was_wrong(tmp_path):
    rec = FlightRecorder(tmp_path, images=True)
    with pytest.raises(RecordError, match="camera 2"):
        rec.add_stack_view(0, 2, VIEW_DEPTH, np.zeros((2, 2), dtype=np.float32))
    with pytest.raises(RecordError, match="H×W float"):
        rec.add_stack_view(0, 0, VIEW_DEPTH, np.zeros((2, 2, 3), dtype=np.uint8))
    rec.close({})
