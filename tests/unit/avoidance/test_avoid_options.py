"""Command-line options the harness passes (--altitude, --baseline straight, --oracle-perfect,
--version) and the closed-loop choices behind them (ground rule, poor-fit skip, texture mask,
blocked weight, yaw at capture time)."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scripted_peer import ScriptedPeer, free_udp_port

from avoidance import __version__
from avoidance.__main__ import apply_overrides, build_parser
from avoidance.app import StackApp
from avoidance.calibration import LEFT, RIGHT, RigCalibration, body_bearings, body_drop_per_depth
from avoidance.camera import wire
from avoidance.command import HeadingController, superpixel_set
from avoidance.config import AvoidConfig, RefineConfig, StackConfig, StereoConfig, load_config
from avoidance.errors import ConfigError, ExitCode
from avoidance.mono import OracleDepthEstimator
from avoidance.refine import ScaleOffsetFilter
from avoidance.stereo import StereoDepth
from avoidance.synthetic import Panel, Scene, render

CALIB = RigCalibration.symmetric(width=160, height=120)


def _args(*argv: str) -> object:
    return build_parser().parse_args(["--goal", "5,0", *argv])


# ------------------------------------------------------------------ parsing and overrides
def test_version_prints_the_package_version() -> None:
    p = subprocess.run([sys.executable, "-m", "avoidance", "--version"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert p.stdout.strip() == __version__


def test_altitude_overrides_the_config() -> None:
    cfg = apply_overrides(load_config(), _args("--altitude", "2.25"))  # type: ignore[arg-type]
    assert cfg.avoid.altitude_m == 2.25
    assert apply_overrides(load_config(), _args()).avoid.altitude_m == load_config().avoid.altitude_m  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", ["-1", "0", "abc", "nan"])
def test_bad_altitude_is_a_usage_error(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _args("--altitude", bad)
    assert exc.value.code == 2
    assert "--altitude" in capsys.readouterr().err


def test_baseline_accepts_only_straight() -> None:
    assert _args("--baseline", "straight").baseline == "straight"  # type: ignore[attr-defined]
    assert _args().baseline is None  # type: ignore[attr-defined]
    with pytest.raises(SystemExit):
        _args("--baseline", "zigzag")


def test_oracle_perfect_is_identity_depth_and_no_refinement() -> None:
    cfg = apply_overrides(load_config(), _args("--oracle-perfect", "--mono", "oracle"))  # type: ignore[arg-type]
    o = cfg.mono.oracle
    assert (o.scale, o.offset_m, o.noise_rel, o.outlier_fraction) == (1.0, 0.0, 0.0, 0.0)
    assert cfg.refine.enabled is False
    assert (cfg.refine.initial_scale, cfg.refine.initial_offset_m) == (1.0, 0.0)
    depth = np.linspace(0.5, 30.0, 160 * 120, dtype=np.float32).reshape(120, 160)
    est = OracleDepthEstimator(o, seed=3).estimate({0: np.zeros((120, 160, 3), np.uint8)}, {0: depth})
    np.testing.assert_array_equal(est[0], depth)


def test_oracle_perfect_with_the_cnn_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="oracle-perfect"):
        apply_overrides(load_config(), _args("--oracle-perfect", "--mono", "cnn"))  # type: ignore[arg-type]


def test_refinement_disabled_skips_stereo_and_keeps_the_initial_map() -> None:
    from avoidance.pipeline import AvoidancePipeline

    cfg = apply_overrides(load_config(), _args("--oracle-perfect", "--mono", "oracle"))  # type: ignore[arg-type]
    rgb, depth = render(Scene(panels=[Panel(2.0, -0.5, 0.5, -1.0, 1.0)], far_wall_m=6.0, texture_seed=2), CALIB)
    pipe = AvoidancePipeline(CALIB, cfg, OracleDepthEstimator(cfg.mono.oracle))
    per = pipe.perceive(rgb, depth, 0)
    assert per.stereo_m == {} and per.update is None
    for c in (LEFT, RIGHT):
        np.testing.assert_allclose(per.refined_m[c][np.isfinite(depth[c])], depth[c][np.isfinite(depth[c])], rtol=1e-6)


# ------------------------------------------------------------------ closed-loop choices
def test_ground_superpixels_do_not_count_as_obstacles() -> None:
    """A flat ground 1.5 m below: without the ground rule it is near mass below (δ_v > 0,
    p_coll > 0); with it the open field is empty."""
    from avoidance.command import image_command

    w, h = CALIB.size
    cam = CALIB.camera(LEFT)
    drop = body_drop_per_depth(cam, w, h)
    u, v = body_bearings(cam, w, h)
    alt = 1.5
    with np.errstate(divide="ignore"):
        depth = np.where(drop > 1e-6, alt / np.maximum(drop, 1e-6), np.inf).astype(np.float32)  # z-depth of the ground
    labels = (np.arange(h)[:, None] // 10 * 100 + np.arange(w)[None, :] // 10).astype(np.int32)
    _, labels = np.unique(labels, return_inverse=True)
    labels = labels.reshape(h, w).astype(np.int32)
    n = int(labels.max()) + 1
    cfg = AvoidConfig(d_c_m=3.0, g_c=4.0)
    fov = (math.radians(cam.hfov_deg), math.radians(cam.vfov_deg))
    raw = image_command(superpixel_set(labels, n, depth, u, v, 50.0), cfg, *fov)
    assert raw.delta_v > 0.0 and raw.p_coll > 0.05
    ground = image_command(superpixel_set(labels, n, depth, u, v, 50.0, drop, alt - 0.3), cfg, *fov)
    assert ground.p_coll < 0.01 and abs(ground.delta_v) < 0.01
    # a pole at 2 m in the same image still counts
    pole = depth.copy()
    pole[: h // 2 + 5, 70:90] = 2.0
    withpole = image_command(superpixel_set(labels, n, pole, u, v, 50.0, drop, alt - 0.3), cfg, *fov)
    assert withpole.p_coll > 0.05


def test_poor_fit_is_skipped_and_holds_exactly() -> None:
    f = ScaleOffsetFilter(RefineConfig(min_points=8, min_r2=0.8, time_constant_s=0.0))
    rng = np.random.default_rng(0)
    x = rng.uniform(1.0, 4.0, 60)
    r = f.update(x, 1.7 * x + 0.6 + rng.normal(0, 0.02, 60), 0)
    assert r.updated
    s, t = f.scale, f.offset_m
    # stereo saturated at ~6 m whatever the mono says (far trees, sky): no correlation
    xf = rng.uniform(1.0, 5.0, 60)
    r = f.update(xf, 5.5 + 0.02 * xf + rng.normal(0.0, 0.4, 60), 100_000_000)
    assert not r.updated and "R^2" in r.reason
    assert (f.scale, f.offset_m) == (s, t)
    # the same stereo, but mono says everything is beyond max_depth_m: held too
    xfar = rng.uniform(8.0, 30.0, 60)
    r = f.update(xfar, 5.5 + 0.02 * xfar + rng.normal(0.0, 0.4, 60), 200_000_000)
    assert not r.updated
    assert (f.scale, f.offset_m) == (s, t)


def test_texture_mask_drops_stereo_on_a_uniform_image() -> None:
    rgb, _ = render(Scene(panels=[Panel(2.0, -0.5, 0.5, -1.0, 1.0)], far_wall_m=6.0, texture_seed=2), CALIB)
    flat = {c: np.full_like(rgb[c], 200) for c in rgb}
    for c in flat:
        flat[c][:, :2] = 0  # a single edge
    st = StereoDepth(CALIB, StereoConfig(min_texture=3.0))
    out = st.compute(flat[LEFT], flat[RIGHT])
    assert all(np.isfinite(out[c]).mean() < 0.01 for c in out)
    textured = st.compute(rgb[LEFT], rgb[RIGHT])
    assert np.isfinite(textured[LEFT]).sum() > 100


def test_blocked_vehicle_is_not_pulled_back_by_the_goal() -> None:
    """Stopped in a pocket (p_coll ~ 1, small δ): with the blocked rule the avoidance keeps
    turning; with it off the heading settles at the goal-pull equilibrium."""

    def run(blocked: float) -> float:
        hc = HeadingController(AvoidConfig(blocked_p_coll=blocked, max_steer_deg=60.0))
        yaw = 0.0
        for k in range(60):
            sp = hc.step(0.1, 0.0, 1.0, (0.0, 0.0, -1.5), yaw, (10.0, 0.0), k * 100_000_000)
            yaw = sp.yaw_rad
        return yaw

    assert math.degrees(run(0.8)) > 45.0
    assert math.degrees(run(1.01)) < 15.0


def test_hold_yaw_uses_the_yaw_at_or_before_the_capture_time() -> None:
    app = StackApp.__new__(StackApp)
    app.client = SimpleNamespace(ap=SimpleNamespace(yaws=[(100, 0.1), (200, 0.2), (300, 0.3)]))  # type: ignore[assignment]
    app.pipeline = SimpleNamespace(heading=SimpleNamespace(psi_prev=0.9))  # type: ignore[assignment]
    assert app._hold_yaw(250) == 0.2
    assert app._hold_yaw(300) == 0.3
    assert app._hold_yaw(50) == 0.9  # nothing that old: the last commanded heading
    assert app._hold_yaw() == 0.3


# ------------------------------------------------------------------ straight baseline, end to end
@pytest.mark.slow
def test_straight_baseline_flies_at_v_max_ignoring_depth(tmp_path: Path) -> None:
    rgb, depth = render(Scene(panels=[Panel(1.5, -1.0, 1.0, -1.0, 1.0)], far_wall_m=4.0, texture_seed=5), CALIB)

    def frames(k: int, pos: object, yaw: float) -> list[bytes]:
        items = [(c, wire.ENC_RGB8, rgb[c]) for c in (0, 1)] + [(c, wire.ENC_DEPTH32F, depth[c]) for c in (0, 1)]
        out = []
        for i, (c, enc, data) in enumerate(items):
            d = data.copy()
            if enc == wire.ENC_RGB8:
                d[0, k % d.shape[1]] ^= 1
            out.append(wire.encode_image(c, enc, k, k * 100_000_000, d, last=i == len(items) - 1))
        return out

    port = free_udp_port()
    peer = ScriptedPeer(port, frames)
    (tmp_path / "rig.yaml").write_text("")
    CALIB.to_yaml(tmp_path / "rig.yaml")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("mavlink: {autopilot_timeout_s: 20, command_ack_timeout_s: 10, camera_startup_timeout_s: 20}\n")
    th = threading.Thread(target=peer.serve, args=(160, 90.0), daemon=True)
    th.start()
    proc = subprocess.run(
        [
            sys.executable, "-m", "avoidance", "--config", str(cfg), "--calibration", str(tmp_path / "rig.yaml"),
            "--mavlink", f"udpin:127.0.0.1:{port}", "--camera", f"tcp://127.0.0.1:{peer.frame_port}",
            "--goal", "6,0", "--mono", "oracle", "--baseline", "straight", "--altitude", "2.0",
        ],
        capture_output=True, text=True, timeout=120,
    )
    th.join(timeout=10)
    assert proc.returncode == int(ExitCode.OK), proc.stderr[-3000:]
    v_max = StackConfig().avoid.v_max_mps
    v_d = peer.log.named["v_d"]
    # a wall 1.5 m ahead fills the view, yet the baseline never brakes nor steers
    assert max(v_d) == pytest.approx(v_max) and sum(v > 0.99 * v_max for v in v_d) >= len(v_d) - 3
    assert all(p == 0.0 for p in peer.log.named["p_coll"])
    assert all(d == 0.0 for d in peer.log.named["delta_h"])
    assert "baseline straight" in proc.stderr and "altitude 2.00 m" in proc.stderr


def test_weights_option_sets_the_cnn_weights_and_names_a_missing_file(tmp_path) -> None:
    w = tmp_path / "w.pt"
    w.write_bytes(b"x")
    cfg = apply_overrides(load_config(), _args("--weights", str(w)))  # type: ignore[arg-type]
    assert cfg.mono.weights == w
    with pytest.raises(ConfigError, match="nope.pt"):
        apply_overrides(load_config(), _args("--weights", str(tmp_path / "nope.pt")))  # type: ignore[arg-type]
