"""The stack's view of a frame (refined depth, superpixel weights): what it holds, what it
costs, and that it crosses the frame transport to the harness (HILV) intact."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from avoidance.calibration import LEFT, RIGHT, RigCalibration
from avoidance.camera import wire
from avoidance.camera.tcp import TcpFrameSource
from avoidance.command import mass_and_weight, superpixel_set
from avoidance.config import load_config
from avoidance.mono import OracleDepthEstimator
from avoidance.pipeline import AvoidancePipeline
from avoidance.synthetic import Panel, Scene, render
from avoidance.view import VIEW_WIDTH_PX, ViewMaker

CALIB = RigCalibration.symmetric(320, 240)
# a near panel on the left, a far one on the right
SCENE = Scene(panels=[Panel(2.0, 0.2, 1.5, -1, 1), Panel(9.0, -2.0, -0.5, -1, 1)], far_wall_m=12.0)


def _perception():  # noqa: ANN202
    cfg = load_config()
    rgb, dep = render(SCENE, CALIB)
    pipe = AvoidancePipeline(CALIB, cfg, OracleDepthEstimator(cfg.mono.oracle, seed=1))
    per = pipe.perceive(rgb, dep, 0)
    pipe.view_labels(per)  # as the stack does before it sends a view
    return cfg, pipe, per


def test_superpixels_are_segmented_only_when_something_uses_them():
    """The corridor law with pixel points (the flying config) needs no superpixels: perceive
    leaves them to the view, which gets the labels perceive would have made; the paper's law
    and superpixel points segment them in perceive, as before."""
    cfg = load_config()
    assert cfg.avoid.law == "corridor" and cfg.refine.points == "pixels"
    rgb, dep = render(SCENE, CALIB)
    pipe = AvoidancePipeline(CALIB, cfg, OracleDepthEstimator(cfg.mono.oracle, seed=1))
    per = pipe.perceive(rgb, dep, 0)
    assert per.labels == {} and per.deferred_rgb is not None
    pipe.view_labels(per)
    for other in (cfg.model_copy(update={"avoid": cfg.avoid.model_copy(update={"law": "paper"})}),
                  cfg.model_copy(update={"refine": cfg.refine.model_copy(update={"points": "superpixels"})})):
        p2 = AvoidancePipeline(CALIB, other, OracleDepthEstimator(other.mono.oracle, seed=1)).perceive(rgb, dep, 0)
        assert p2.deferred_rgb is None and set(p2.labels) == {LEFT, RIGHT}
        for c in (LEFT, RIGHT):
            np.testing.assert_array_equal(per.labels[c][0], p2.labels[c][0])
            assert per.labels[c][1] == p2.labels[c][1]
    # one camera: no stereo, so no superpixels for the refinement nor the view (as before)
    one = pipe.perceive({LEFT: rgb[LEFT]}, {LEFT: dep[LEFT]}, 100_000_000)
    pipe.view_labels(one)
    assert one.labels == {} and one.deferred_rgb is None


def test_view_holds_the_refined_depth_and_weights_downsampled():
    cfg, _pipe, per = _perception()
    assert per.labels, "both cameras with stereo: the frame has superpixels"
    imgs = ViewMaker(CALIB, cfg.avoid).images(per)
    assert [(c, k) for c, k, _ in imgs] == [(LEFT, wire.VIEW_DEPTH), (LEFT, wire.VIEW_WEIGHTS),
                                            (RIGHT, wire.VIEW_DEPTH), (RIGHT, wire.VIEW_WEIGHTS)]
    for cam, kind, a in imgs:
        assert a.dtype == np.float32 and a.ndim == 2 and a.shape[1] <= VIEW_WIDTH_PX
        if kind == wire.VIEW_DEPTH:
            np.testing.assert_array_equal(a, per.refined_m[cam][::4, ::4])
        else:
            assert np.isfinite(a).all() and (a >= 0).all()


def test_weights_are_the_command_laws_and_near_central_superpixels_weigh_most():
    cfg, _pipe, per = _perception()
    w = dict(((c, k), a) for c, k, a in ViewMaker(CALIB, cfg.avoid).images(per))
    left_w, left_d = w[(LEFT, wire.VIEW_WEIGHTS)], w[(LEFT, wire.VIEW_DEPTH)]
    near = np.isfinite(left_d) & (left_d < 3.0)
    far = np.isfinite(left_d) & (left_d > 8.0)
    assert near.any() and far.any()
    assert np.median(left_w[near]) > 3 * np.median(left_w[far])
    # the sum over superpixels is the law's phi_h (mass times horizontal weight)
    from avoidance.calibration import body_bearings

    lab, n = per.labels[LEFT]
    u, v = body_bearings(CALIB.camera(LEFT), 320, 240)
    from avoidance.superpixels import to_grid

    sp = superpixel_set(lab, n, per.refined_m[LEFT], to_grid(u, lab.shape), to_grid(v, lab.shape), cfg.avoid.max_depth_m)
    mass, w_h = mass_and_weight(sp, cfg.avoid, np.radians(CALIB.camera(LEFT).hfov_deg))
    assert float(left_w.max()) == pytest.approx(float((mass * w_h).max()), rel=1e-5)


def test_without_superpixels_each_pixel_counts_alone():
    cfg, pipe, _ = _perception()
    rgb, dep = render(SCENE, CALIB)
    per = pipe.perceive({LEFT: rgb[LEFT]}, {LEFT: dep[LEFT]}, 100_000_000)  # one camera: no stereo
    imgs = ViewMaker(CALIB, cfg.avoid).images(per)
    assert [(c, k) for c, k, _ in imgs] == [(LEFT, wire.VIEW_DEPTH), (LEFT, wire.VIEW_WEIGHTS)]
    d, w = imgs[0][2], imgs[1][2]
    assert w.shape == d.shape and np.isfinite(w).all()
    assert w.max() <= 1.0 + 1e-6  # e^min(0, d_c - d) * W_h with area 1


def test_view_costs_little_beside_the_frame():
    cfg, pipe, per = _perception()
    rgb, dep = render(SCENE, CALIB)
    vm = ViewMaker(CALIB, cfg.avoid)
    vm.images(per)  # bearings cached
    t0 = time.perf_counter()
    for _ in range(10):
        pipe.perceive(rgb, dep, 0)
    frame_s = (time.perf_counter() - t0) / 10
    t0 = time.perf_counter()
    for _ in range(10):
        vm.images(per)
    view_s = (time.perf_counter() - t0) / 10
    assert view_s < 0.1 * frame_s, (view_s, frame_s)


def test_view_crosses_the_frame_transport_before_the_ack():
    from hil.frames_server import ENC_RGB8, FrameServer, Image, View

    got: list[View] = []
    with FrameServer() as server:
        server.on_view = got.append
        box: dict[str, TcpFrameSource] = {}
        th = threading.Thread(target=lambda: box.setdefault("s", TcpFrameSource(server.host, server.port)))
        th.start()
        server.wait_for_client(10.0)
        th.join()
        src = box["s"]
        img = np.zeros((4, 6, 3), dtype=np.uint8)
        server.send_frame_set(7, 123_000_000, [Image(0, ENC_RGB8, img), Image(1, ENC_RGB8, img)])
        fs = src.read(5.0)
        assert fs is not None and fs.want_view
        a = np.arange(12, dtype=np.float32).reshape(3, 4)
        src.publish_view(fs, [(0, wire.VIEW_DEPTH, a), (1, wire.VIEW_WEIGHTS, a * 2)])
        src.ack(fs, True)
        ack = server.wait_ack(5.0)
        assert ack.seq == 7 and ack.answered
        assert [(v.seq, v.capture_time_ns, v.camera_id, v.kind) for v in got] == [
            (7, 123_000_000, 0, wire.VIEW_DEPTH), (7, 123_000_000, 1, wire.VIEW_WEIGHTS)]
        np.testing.assert_array_equal(got[1].data, a * 2)
        # no one asks: the flag is off
        server.on_view = None
        server.send_frame_set(8, 223_000_000, [Image(0, ENC_RGB8, img)])
        fs2 = src.read(5.0)
        assert fs2 is not None and not fs2.want_view
        src.close()


def test_with_the_altitude_the_ground_weighs_as_far_as_in_the_law():
    from avoidance.config import OracleConfig

    cfg = load_config()
    perfect = OracleConfig(scale=1.0, offset_m=0.0, noise_rel=0.0, outlier_fraction=0.0)
    cfg = cfg.model_copy(update={"refine": cfg.refine.model_copy(update={"initial_scale": 1.0,
                                                                          "initial_offset_m": 0.0})})
    scene = Scene(panels=[Panel(6.0, -0.5, 0.5, -1.5, 1)], far_wall_m=30.0, ground_z_m=-1.5)
    rgb, dep = render(scene, CALIB)
    pipe = AvoidancePipeline(CALIB, cfg, OracleDepthEstimator(perfect, seed=1))
    per = pipe.perceive(rgb, dep, 0)
    vm = ViewMaker(CALIB, cfg.avoid)
    blind = dict(((c, k), a) for c, k, a in vm.images(per))[(LEFT, wire.VIEW_WEIGHTS)]
    level = dict(((c, k), a) for c, k, a in vm.images(per, altitude_m=1.5))[(LEFT, wire.VIEW_WEIGHTS)]
    bottom = slice(-6, None)  # the image's lowest rows: the ground just below the camera
    assert float(np.median(level[bottom])) < 0.2 * float(np.median(blind[bottom]))
