"""Recorder -> rosbag2/MCAP -> load_record gives back what was written."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hil_record_flightgen import DT_NS, FRAME_EVERY, ORIGIN_ENU, depth, image, state, write_step
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.highlevel import AnyReader

from hil.record import (
    FlightRecorder,
    RecordError,
    iter_camera_frames,
    load_record,
    recorded_commands,
)
from hil.record import topics as tp
from hil.record.record import FlightRecord

N = 100


def assert_same(a: FlightRecord, b: FlightRecord, atol: float = 1e-12) -> None:
    assert np.array_equal(a.t_ns, b.t_ns)
    for name in ("truth_position_enu", "truth_velocity_enu", "truth_quat_xyzw",
                 "est_position_ned", "est_velocity_ned", "min_clearance_m"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, rtol=0, err_msg=name)
    dyaw = np.angle(np.exp(1j * (a.est_yaw_ned_rad - b.est_yaw_ned_rad)))
    assert np.all(np.abs(dyaw) <= atol)
    ca, cb = a.commands, b.commands
    assert np.array_equal(ca.t_applied_ns, cb.t_applied_ns)
    assert np.array_equal(ca.capture_ns, cb.capture_ns)
    np.testing.assert_array_equal(ca.velocity_ned, cb.velocity_ned)
    np.testing.assert_array_equal(ca.yaw_rad, cb.yaw_rad)
    np.testing.assert_array_equal(ca.yaw_rate_radps, cb.yaw_rate_radps)  # NaN == NaN here
    assert np.array_equal(ca.type_mask, cb.type_mask) and np.array_equal(ca.frame, cb.frame)
    assert a.values.keys() == b.values.keys()
    for k in a.values:
        assert np.array_equal(a.values[k].t_ns, b.values[k].t_ns)
        assert np.array_equal(a.values[k].value, b.values[k].value)
    assert a.events == b.events
    assert a.collisions == b.collisions
    assert np.array_equal(a.frames.seq, b.frames.seq)
    assert np.array_equal(a.frames.capture_ns, b.frames.capture_ns)
    assert a.frames.images == b.frames.images
    assert a.summary == b.summary
    assert (a.est_origin_enu is None) == (b.est_origin_enu is None)
    if a.est_origin_enu is not None:
        np.testing.assert_array_equal(a.est_origin_enu, b.est_origin_enu)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FlightRecord]:
    out = tmp_path_factory.mktemp("flight")
    rec = FlightRecorder(out, images=True, depth=True)
    for k in range(N):
        write_step(rec, k)
    record = rec.close({"scenario": "synthetic", "real_time_factor": math.nan})
    return out, record


def test_recorder_record_matches_what_was_written(flight: tuple[Path, FlightRecord]) -> None:
    _, r = flight
    assert r.complete and len(r.t_ns) == N
    s = state(37)
    assert r.t_ns[37] == 37 * DT_NS
    np.testing.assert_array_equal(r.truth_position_enu[37], s["truth_position_enu"])
    assert r.est_yaw_ned_rad[37] == s["est_yaw_ned_rad"]
    assert len(r.commands) == N // FRAME_EVERY
    assert math.isnan(r.commands.yaw_rate_radps[0])
    assert r.summary == {"scenario": "synthetic", "real_time_factor": None}
    assert r.image_counts["left_rgb"] == N // FRAME_EVERY
    assert r.image_counts["right_rgb"] == N // FRAME_EVERY - 5  # seq 3, 8, 13, 18, 23 dropped
    assert r.collisions[0].other == "tree_3" and r.events[0].text == "OFFBOARD"


@pytest.mark.parametrize("prefer", ["bag", "jsonl"])
def test_load_record_equals_recorder(flight: tuple[Path, FlightRecord], prefer: str) -> None:
    out, r = flight
    loaded = load_record(out, prefer=prefer)
    assert loaded.source == prefer and loaded.complete
    assert_same(r, loaded)


def test_load_record_accepts_bag_dir_mcap_and_parent(flight: tuple[Path, FlightRecord]) -> None:
    out, r = flight
    for p in (out / "bag", next((out / "bag").glob("*.mcap"))):
        assert_same(r, load_record(p))
    with pytest.raises(RecordError, match="no flight record"):
        load_record(out / "missing")


def test_runner_layout_report_bag(tmp_path: Path) -> None:
    """The runner records into REPORT/bag (so the rosbag is REPORT/bag/bag): REPORT loads."""
    rec = FlightRecorder(tmp_path / "report" / "bag", images=True)
    for k in range(12):
        write_step(rec, k)
    r = rec.close()
    for p in (tmp_path / "report", tmp_path / "report" / "bag", tmp_path / "report" / "bag" / "bag"):
        assert_same(r, load_record(p))
    assert len(list(iter_camera_frames(tmp_path / "report"))) == 3
    from hil.record import resolve_bag

    assert resolve_bag(tmp_path / "report") == tmp_path / "report" / "bag" / "bag"


def test_bag_is_standard_rosbag2_mcap(flight: tuple[Path, FlightRecord]) -> None:
    out, _ = flight
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts["/camera/left/image_raw"] == N // FRAME_EVERY
    assert counts["/camera/right/depth"] == N // FRAME_EVERY
    assert counts["/odom/truth"] == counts["/odom/estimate"] == N
    assert counts["/stack/values/p_coll"] == N // FRAME_EVERY
    assert json.loads(meta["custom_data"]["hil_summary"])["scenario"] == "synthetic"
    with AnyReader([out / "bag"]) as reader:  # the bag's own typestore, as a foreign tool reads it
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/odom/truth"] == "nav_msgs/msg/Odometry"
        assert types["/camera/left/image_raw"] == "sensor_msgs/msg/Image"
        conn = [c for c in reader.connections if c.topic == "/odom/truth"]
        _, t, raw = next(reader.messages(connections=conn))
        msg = reader.deserialize(raw, conn[0].msgtype)
    assert msg.header.frame_id == "map" and msg.child_frame_id == "base_link"
    assert tp.stamp_ns(msg.header) == t == 0
    # twist is in the body frame (REP-105): the true ENU velocity rotated into FLU
    v_body = np.array([msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z])
    from vehicle.frames import quat_xyzw_to_matrix

    s = state(0)
    np.testing.assert_allclose(quat_xyzw_to_matrix(s["truth_quat_xyzw"]) @ v_body, s["truth_velocity_enu"], atol=1e-12)


def test_estimate_odometry_is_enu(flight: tuple[Path, FlightRecord]) -> None:
    out, _ = flight
    with AnyReader([out / "bag"], default_typestore=tp.TYPESTORE) as reader:
        conn = [c for c in reader.connections if c.topic == "/odom/estimate"]
        _, _, raw = next(reader.messages(connections=conn))
        msg = reader.deserialize(raw, conn[0].msgtype)
    s = state(0)
    p = msg.pose.pose.position
    # NED (x north, y east, z down) -> ENU
    assert (p.x, p.y, p.z) == pytest.approx((s["est_position_ned"][1], s["est_position_ned"][0], 2.0))
    assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link_est"
    with AnyReader([out / "bag"], default_typestore=tp.TYPESTORE) as reader:
        conn = [c for c in reader.connections if c.topic == "/tf_static"]
        _, _, raw = next(reader.messages(connections=conn))
        tf = reader.deserialize(raw, conn[0].msgtype).transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("map", "odom")
    assert (tf.transform.translation.x, tf.transform.translation.y) == (ORIGIN_ENU[0], ORIGIN_ENU[1])


def test_estimate_in_world_frame(flight: tuple[Path, FlightRecord]) -> None:
    _, r = flight
    e = r.est_position_enu()
    s = state(5)
    n, east, d = s["est_position_ned"]
    np.testing.assert_allclose(e[5], [ORIGIN_ENU[0] + east, ORIGIN_ENU[1] + n, ORIGIN_ENU[2] - d])
    np.testing.assert_allclose(r.est_position_enu([0.0, 0.0]), [[ee, nn, -dd] for nn, ee, dd in r.est_position_ned])


def test_iter_camera_frames_gives_back_pixels(flight: tuple[Path, FlightRecord]) -> None:
    out, _ = flight
    frames = list(iter_camera_frames(out))
    assert [f[0] for f in frames] == list(range(N // FRAME_EVERY))
    for seq, cap, rgb, dep in frames:
        assert cap == seq * FRAME_EVERY * DT_NS
        assert np.array_equal(rgb[0], image(seq, 0))
        if seq % 5 == 3:
            assert 1 not in rgb
        else:
            assert np.array_equal(rgb[1], image(seq, 1))
        assert np.array_equal(dep[1], depth(seq, 1)) and dep[1].dtype == np.float32


def test_recorded_commands(flight: tuple[Path, FlightRecord]) -> None:
    out, r = flight
    cmds = recorded_commands(out / "bag")
    assert np.array_equal(cmds.capture_ns, r.commands.capture_ns)
    assert np.array_equal(cmds.t_applied_ns - cmds.capture_ns, np.full(len(cmds), 80_000_000))
    np.testing.assert_array_equal(cmds.velocity_ned[:, 1], -0.5)


def test_foreign_bag_without_frame_sets_is_grouped_by_stamp(tmp_path: Path) -> None:
    """A bag of real camera data: only the image topics, stereo pairs a little out of sync."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(tmp_path / "real", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cl = w.add_connection("/camera/left/image_raw", tp.T_IMAGE, typestore=tp.TYPESTORE)
        cr = w.add_connection("/camera/right/image_raw", tp.T_IMAGE, typestore=tp.TYPESTORE)
        for k in range(3):
            t = 1_000_000_000 + k * 100_000_000
            for conn, cam, dt in ((cl, 0, 0), (cr, 1, 2_000_000)):
                msg = tp.rgb_image(t + dt, "cam", image(k, cam), "img")
                w.write(conn, t + dt, tp.TYPESTORE.serialize_cdr(msg, tp.T_IMAGE))
    frames = list(iter_camera_frames(tmp_path / "real", sync_tolerance_ns=5_000_000))
    assert [(f[0], f[1], sorted(f[2])) for f in frames] == [
        (k, 1_000_000_000 + k * 100_000_000, [0, 1]) for k in range(3)
    ]
    assert np.array_equal(frames[2][2][1], image(2, 1))


def test_recorder_rejects_bad_input(tmp_path: Path) -> None:
    rec = FlightRecorder(tmp_path, images=True)
    with pytest.raises(RecordError, match="truth_position_enu"):
        rec.add_state(0, **{**state(0), "truth_position_enu": [1.0, 2.0]})
    with pytest.raises(RecordError, match="integer number of sim nanoseconds"):
        rec.add_event(1.5, "x", "y")  # type: ignore[arg-type]
    with pytest.raises(RecordError, match="seq must be an integer number of frame sets"):
        rec.add_images(0, 1.0, left_rgb=image(0, 0))  # type: ignore[arg-type]
    with pytest.raises(RecordError, match="must be >= 0"):
        rec.add_state(-1, **state(0))
    with pytest.raises(RecordError, match="left_rgb"):
        rec.add_images(0, 0, left_rgb=np.zeros((4, 4), dtype=np.uint8))
    with pytest.raises(RecordError, match="not a valid topic token"):
        rec.add_stack_value(0, "p-coll", 0.1)
    rec.close()
    with pytest.raises(RecordError, match="closed"):
        rec.add_event(0, "x", "y")
    with pytest.raises(RecordError, match="already holds a flight record"):
        FlightRecorder(tmp_path)


def test_exception_in_with_block_still_closes(tmp_path: Path) -> None:
    with pytest.raises(ZeroDivisionError), FlightRecorder(tmp_path, images=False) as rec:
        rec.add_state(0, **state(0))
        rec.add_images(0, 0, left_rgb=image(0, 0))  # images off: listed, pixels not stored
        _ = 1 / 0
    r = load_record(tmp_path)
    assert r.complete and r.source == "bag" and len(r.t_ns) == 1
    assert r.summary["aborted"].startswith("ZeroDivisionError")
    assert r.image_counts == {"left_rgb": 1}
    assert list(iter_camera_frames(tmp_path)) == [(0, 0, {}, {})]


finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=15, deadline=None)
@given(
    rows=st.lists(
        st.tuples(st.lists(finite, min_size=13, max_size=13), st.floats(-math.pi, math.pi)),
        min_size=1,
        max_size=8,
    ),
    quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1),
)
def test_property_state_round_trip(
    tmp_path_factory: pytest.TempPathFactory, rows: list[tuple[list[float], float]], quat: list[float]
) -> None:
    out = tmp_path_factory.mktemp("prop")
    q = np.asarray(quat) / np.linalg.norm(quat)
    rec = FlightRecorder(out, images=False)
    for k, (v, yaw) in enumerate(rows):
        rec.add_state(k * 1000, truth_position_enu=v[0:3], truth_velocity_enu=v[3:6], truth_quat_xyzw=q,
                      est_position_ned=v[6:9], est_velocity_ned=v[9:12], est_yaw_ned_rad=yaw,
                      min_clearance_m=v[12])
    r = rec.close()
    loaded = load_record(out, prefer="bag")
    scale = 1e-9 * max(1.0, float(np.abs([v for v, _ in rows]).max()))
    assert_same(r, loaded, atol=scale)
