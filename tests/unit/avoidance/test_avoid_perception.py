"""Config, calibration, stereo, refinement, command sign convention, health, sources."""

from __future__ import annotations

import re
import socket
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from avoidance.calibration import LEFT, RIGHT, RigCalibration, body_bearings, load_calibration
from avoidance.camera import wire
from avoidance.camera.base import FrameSet, Image, open_source
from avoidance.command import SuperpixelSet, image_command
from avoidance.config import AvoidConfig, HealthConfig, RefineConfig, StereoConfig, load_config
from avoidance.errors import CalibrationError, CameraError, ConfigError, StreamEndedError
from avoidance.health import FrameHealthMonitor
from avoidance.mono import OracleDepthEstimator
from avoidance.pipeline import AvoidancePipeline
from avoidance.refine import ScaleOffsetFilter
from avoidance.stereo import StereoDepth
from avoidance.synthetic import Panel, Scene, render


def test_default_config_loads_and_unknown_key_is_named(tmp_path: Path) -> None:
    cfg = load_config()
    assert cfg.mavlink.source_component == 196 and cfg.health.dropout_timeout_s == 0.5
    bad = tmp_path / "c.yaml"
    bad.write_text("avoid: {d_c_m: 2.0, v_maxx: 3}\n")
    with pytest.raises(ConfigError, match=re.escape(f"{bad}: avoid.v_maxx: unknown key")):
        load_config(bad)


def test_calibration_roundtrip_and_errors(tmp_path: Path) -> None:
    c = RigCalibration.symmetric()
    p = tmp_path / "rig.yaml"
    c.to_yaml(p)
    c2 = load_calibration(p)
    assert np.allclose(c2.camera(LEFT).K, c.camera(LEFT).K)
    r, t = c2.relative_pose()
    assert np.degrees(np.arccos((np.trace(r) - 1) / 2)) == pytest.approx(30.0, abs=1e-6)
    assert np.linalg.norm(t) == pytest.approx(0.12)
    p.write_text(p.read_text().replace("hfov_deg: 82.0", "hfov_deg: -1"))
    with pytest.raises(CalibrationError, match=re.escape(f"{p}: cameras.left.hfov_deg: ")):
        load_calibration(p)


def test_bearings_sign_convention() -> None:
    c = RigCalibration.symmetric()
    u, v = body_bearings(c.camera(LEFT), 320, 240)
    assert u[120, 0] < -0.9 and u[120, 319] > 0.4  # left camera sees mostly left (u < 0)
    assert v[0, 160] < 0 < v[239, 160]  # image top is up (v < 0)


@pytest.mark.parametrize("seed", [0, 1])
def test_stereo_depth_median_error_within_5_percent_at_320x240(seed: int) -> None:
    c = RigCalibration.symmetric(320, 240)
    rng = np.random.default_rng(seed)
    panels = [Panel(float(rng.uniform(1.5, 5.5)), float(y), float(y) + 0.8, -1.0, 1.0) for y in (-1.2, -0.2, 0.6)]
    rgb, dep = render(Scene(panels=panels, far_wall_m=9.0, ground_z_m=-1.4, texture_seed=seed), c)
    st = StereoDepth(c, StereoConfig()).compute(rgb[LEFT], rgb[RIGHT])
    for cam in (LEFT, RIGHT):
        m = np.isfinite(st[cam]) & (dep[cam] < 6.0)
        assert m.sum() > 5000
        rel = np.abs(st[cam][m] - dep[cam][m]) / dep[cam][m]
        assert float(np.median(rel)) <= 0.05


def test_stereo_rejects_a_rig_without_overlap() -> None:
    c = RigCalibration.symmetric(hfov_deg=60.0, yaw_deg=40.0)
    with pytest.raises(CalibrationError, match="overlap"):
        StereoDepth(c, StereoConfig())


def test_refinement_recovers_oracle_scale_and_offset() -> None:
    """The affine fit (eq. 3 on reliable superpixels, the paper's refinement and the flying
    config's) recovers the oracle's scale and offset."""
    flying = load_config()
    # one frame's fit: start_from_initial (flying) would move s by the filter, from s = 1
    refine = flying.refine.model_copy(update={"model": "affine", "points": "superpixels", "min_points": 8,
                                              "outlier_rel": 0.5, "max_depth_m": 5.0, "start_from_initial": False})
    cfg = flying.model_copy(update={"refine": refine})
    c = RigCalibration.symmetric(320, 240)
    panels = [Panel(2.0, -0.6, 0.0, -1, 1), Panel(3.5, 0.0, 0.7, -1, 1), Panel(5.0, -1.5, -0.6, -1, 1)]
    rgb, dep = render(Scene(panels=panels, far_wall_m=7.0, ground_z_m=-1.4), c)
    pipe = AvoidancePipeline(c, cfg, OracleDepthEstimator(cfg.mono.oracle, seed=3))
    per = pipe.perceive(rgb, dep, 0)
    assert per.update is not None and per.update.updated
    assert pipe.filter.scale == pytest.approx(cfg.mono.oracle.scale, rel=0.1)
    m = np.isfinite(dep[LEFT]) & (dep[LEFT] < 6)
    rel = np.abs(per.refined_m[LEFT][m] - dep[LEFT][m]) / dep[LEFT][m]
    assert float(np.median(rel)) < 0.06
    # one camera missing: no stereo, s and t held exactly
    s, t = pipe.filter.scale, pipe.filter.offset_m
    per2 = pipe.perceive({LEFT: rgb[LEFT]}, {LEFT: dep[LEFT]}, 100_000_000)
    assert per2.update is None and (pipe.filter.scale, pipe.filter.offset_m) == (s, t)


def test_scale_refinement_recovers_an_oracle_scale() -> None:
    """The scale fit on stereo pixels (refine.model: scale, points: pixels) recovers a pure
    scale error of the mono depth (it holds t, so an oracle offset is not its job)."""
    base = load_config()
    refine = base.refine.model_copy(update={"model": "scale", "points": "pixels", "min_points": 60,
                                            "outlier_rel": 0.4, "max_depth_m": 4.0, "start_from_initial": False})
    cfg = base.model_copy(update={"refine": refine})
    oracle = cfg.mono.oracle.model_copy(update={"offset_m": 0.0})
    c = RigCalibration.symmetric(320, 240)
    panels = [Panel(2.0, -0.6, 0.0, -1, 1), Panel(3.5, 0.0, 0.7, -1, 1), Panel(5.0, -1.5, -0.6, -1, 1)]
    rgb, dep = render(Scene(panels=panels, far_wall_m=7.0, ground_z_m=-1.4), c)
    pipe = AvoidancePipeline(c, cfg, OracleDepthEstimator(oracle, seed=3))
    per = pipe.perceive(rgb, dep, 0)
    assert per.update is not None and per.update.updated
    assert pipe.filter.scale == pytest.approx(oracle.scale, rel=0.03)  # measured 1.696 for 1.7
    assert pipe.filter.offset_m == 0.0
    m = np.isfinite(dep[LEFT]) & (dep[LEFT] < 6)
    rel = np.abs(per.refined_m[LEFT][m] - dep[LEFT][m]) / dep[LEFT][m]
    assert float(np.median(rel)) < 0.04  # measured 0.014


def test_filter_first_order_step() -> None:
    f = ScaleOffsetFilter(RefineConfig(min_points=3, time_constant_s=1.0))
    x = np.linspace(1, 5, 20)
    f.update(x, 2 * x + 1, 0)
    assert (f.scale, f.offset_m) == pytest.approx((2.0, 1.0))
    f.update(x, 3 * x + 1, 1_000_000_000)  # one time constant: 63 % of the way
    assert f.scale == pytest.approx(2.0 + (1 - np.exp(-1.0)), rel=1e-6)


def _sp(u: float, d: float) -> SuperpixelSet:
    return SuperpixelSet(np.array([d, 30.0]), np.array([100.0, 100.0]), np.array([u, 0.0]), np.array([0.0, 0.0]), 200)


def test_steering_pushes_away_from_the_near_side() -> None:
    cfg = AvoidConfig()
    left = image_command(_sp(-0.4, 1.0), cfg, 1.43, 1.1)
    right = image_command(_sp(0.4, 1.0), cfg, 1.43, 1.1)
    assert left.delta_h > 0  # obstacle on the left -> steer right (positive)
    assert right.delta_h < 0
    assert left.delta_h == pytest.approx(-right.delta_h)
    assert 0 <= left.p_coll <= 1


def _img(seq: int, t_ns: int, cam: int, data: np.ndarray) -> Image:
    return Image(cam, seq, t_ns, 0, data)


def test_health_detects_frozen_garbage_and_out_of_sync() -> None:
    c = RigCalibration.symmetric(160, 120)
    rgb, _ = render(Scene(panels=[Panel(3, -1, 1, -1, 1)]), c)
    mon = FrameHealthMonitor(HealthConfig())

    def fs(seq: int, tl: int, tr: int, left: np.ndarray, right: np.ndarray) -> FrameSet:
        return FrameSet(seq, rgb={0: _img(seq, tl, 0, left), 1: _img(seq, tr, 1, right)})

    def bump(a: np.ndarray, k: int) -> np.ndarray:
        b = a.copy()
        b[0, k] ^= 1
        return b

    r = mon.check(fs(0, 0, 0, rgb[0], rgb[1]))
    assert set(r.good) == {0, 1}
    r = mon.check(fs(1, 100, 100, rgb[0], bump(rgb[1], 1)))  # left: identical content
    assert set(r.good) == {1} and "frozen" in r.reasons[0]
    noise = np.random.default_rng(0).integers(0, 256, rgb[0].shape, dtype=np.uint8)
    r = mon.check(fs(2, 200, 200, noise, np.zeros_like(rgb[1])))
    assert r.good == {} and "noise" in r.reasons[0] and "constant" in r.reasons[1]
    r = mon.check(fs(3, 300_000_000, 320_000_000, bump(rgb[0], 3), bump(rgb[1], 3)))
    assert set(r.good) == {1} and "out of sync" in r.reasons[0]
    assert not r.critical
    empty = FrameSet(4, marker_time_ns=900_000_000)
    assert mon.check(empty).critical  # nothing good for 0.58 s > 0.5 s
    r = mon.check(fs(5, 1_000_000_000, 1_000_000_000, bump(rgb[0], 5), bump(rgb[1], 5)))
    assert set(r.good) == {0, 1} and not r.critical  # resumes


def test_tcp_source_reads_sets_and_acks() -> None:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    img = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    dep = np.full((4, 5), 2.5, np.float32)
    got: list[bytes] = []

    def harness() -> None:
        conn, _ = srv.accept()
        conn.sendall(wire.encode_image(0, 0, 7, 123, img, False) + wire.encode_image(0, 1, 7, 123, dep, True))
        got.append(conn.recv(40))
        conn.sendall(wire.encode_end())
        conn.close()

    th = threading.Thread(target=harness)
    th.start()
    src = open_source(f"tcp://127.0.0.1:{port}")
    fs = src.read(5.0)
    assert fs is not None and fs.seq == 7 and fs.capture_time_ns == 123
    assert np.array_equal(fs.rgb[0].data, img) and np.array_equal(fs.depth[0].data, dep)
    src.ack(fs, True)
    with pytest.raises(CameraError):
        src.ack(fs, True)  # exactly once
    with pytest.raises(StreamEndedError):
        src.read(5.0)
    th.join()
    hd = wire.unpack_header(got[0])
    assert (hd.magic, hd.seq, hd.capture_time_ns, hd.encoding) == (b"HILA", 7, 123, wire.ACK_ANSWERED)
    with pytest.raises(CameraError, match="payload_len"):
        wire.unpack_header(wire.pack_header(wire.Header(b"HILF", 1, 0, 0, 1, 1, 1, 4, 4, 10)))


def test_folder_and_bag_sources(tmp_path: Path) -> None:
    c = RigCalibration.symmetric(64, 48)
    rgb, dep = render(Scene(panels=[Panel(3, -1, 1, -1, 1)]), c)
    for k in range(2):
        cv2.imwrite(str(tmp_path / f"left_{k}.png"), rgb[0][:, :, ::-1])
        if k == 0:
            cv2.imwrite(str(tmp_path / f"right_{k}.png"), rgb[1][:, :, ::-1])
    np.save(tmp_path / "left_0.depth.npy", dep[0])
    src = open_source(f"folder:{tmp_path}?fps=20")
    a, b = src.read(0), src.read(0)
    assert a is not None and b is not None
    assert np.array_equal(a.rgb[0].data, rgb[0]) and 0 in a.depth and set(b.rgb) == {0}
    assert b.capture_time_ns == 50_000_000
    with pytest.raises(StreamEndedError):
        src.read(0)

    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    msg_t, hdr_t, time_t = (ts.types[n] for n in ("sensor_msgs/msg/Image", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    bag = tmp_path / "bag"
    with Writer(bag, version=8) as w:
        conns = {t: w.add_connection(t, msg_t.__msgtype__, typestore=ts) for t in ("/camera/left/image_raw", "/camera/right/image_raw")}
        for k in range(3):
            for topic, im in (("/camera/left/image_raw", rgb[0]), ("/camera/right/image_raw", rgb[1])):
                stamp = time_t(sec=1, nanosec=k * 100_000_000)
                m = msg_t(header=hdr_t(stamp=stamp, frame_id="cam"), height=48, width=64, encoding="rgb8",
                          is_bigendian=0, step=64 * 3, data=im.ravel())
                w.write(conns[topic], 1_000_000_000 + k * 100_000_000, ts.serialize_cdr(m, msg_t.__msgtype__))
    bsrc = open_source(f"bag:{bag}")
    sets = [bsrc.read(0) for _ in range(3)]
    assert [s.capture_time_ns for s in sets if s] == [1_000_000_000, 1_100_000_000, 1_200_000_000]
    assert all(s is not None and set(s.rgb) == {0, 1} for s in sets)
    assert np.array_equal(sets[0].rgb[1].data, rgb[1])  # type: ignore[union-attr]
    with pytest.raises(StreamEndedError):
        bsrc.read(0)
    bsrc.close()
