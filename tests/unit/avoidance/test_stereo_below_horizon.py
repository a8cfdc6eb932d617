"""Stereo below the horizon (avoidance.pipeline, ``corridor.stereo_min_elevation_deg``).

A beam at flight height whose top lies just under the cameras fills the lower half of the
view; its top face, seen at a grazing angle, looks like ground to the network, so the refined
depth puts it on the ground and the corridor drops it. Stereo measures it where it is, once
``stereo_min_elevation_deg`` lets stereo count below the horizon (-40 here; the shipped -3
does not: docs/stack.md, "fifth session", says why it stays). These tests pin both sides of
that option: such a surface becomes corridor points, and the ground, matched with the errors
SGBM makes, does not."""

from __future__ import annotations

import numpy as np

from avoidance.calibration import LEFT, RigCalibration
from avoidance.config import load_config
from avoidance.corridor import CameraRays, points_from_depth
from avoidance.mono import OracleDepthEstimator
from avoidance.pipeline import AvoidancePipeline, Perception, StageTimes

ALT_M = 1.5


def _setup(min_elevation_deg: float = -40.0):
    cfg = load_config()
    cfg = cfg.model_copy(
        update={"corridor": cfg.corridor.model_copy(update={"stereo_min_elevation_deg": min_elevation_deg})}
    )
    p = AvoidancePipeline(RigCalibration.symmetric(160, 120), cfg, OracleDepthEstimator(cfg.mono.oracle, seed=0))
    rays = p._geometry(160, 120).rays[LEFT]
    r = rays.rays_flu
    elev = np.degrees(np.arctan2(r[..., 2], np.hypot(r[..., 0], r[..., 1])))
    bearing = np.degrees(np.arctan2(-r[..., 1], r[..., 0]))  # > 0 right
    # the network's reading: the ground where a ray meets it, far (30 m) above the horizon
    down = r[..., 2] < -1e-6
    ground = np.where(down, (ALT_M + rays.origin_flu_m[2]) / np.maximum(-r[..., 2], 1e-9), 30.0)
    refined = np.minimum(ground, 30.0).astype(np.float32)
    return cfg, p, rays, elev, bearing, refined


def _stereo_points(cfg, p, rays, refined, stereo):
    per = Perception({LEFT: refined}, {LEFT: stereo.astype(np.float32)}, {}, None, StageTimes(0, 0, 0, 0, 0))
    sd = p._stereo_depth(per, LEFT, rays, None)
    if sd is None:
        return np.zeros((0, 2))
    return points_from_depth(sd, CameraRays(rays.rays_flu, rays.origin_flu_m, 1), ALT_M, cfg.corridor)


def _beam_face(rays, bearing):
    """A vertical face 0.8 m ahead, 0.2-0.45 m under the camera (a 0.25 m beam at flight
    height whose top is just below the cameras), in the overlap: its pixels and their depth."""
    r = rays.rays_flu
    z_depth = 0.8 / r[..., 0]  # unit-z rays: the depth that puts the point 0.8 m ahead
    drop = -(z_depth * r[..., 2] + rays.origin_flu_m[2])
    return (drop >= 0.2) & (drop <= 0.45) & (np.abs(bearing) < 10.0), z_depth


def test_a_beam_under_the_horizon_that_the_network_reads_as_ground_is_seen_by_stereo():
    cfg, p, rays, elev, bearing, refined = _setup()
    on_face, z_depth = _beam_face(rays, bearing)
    assert on_face.sum() > 100 and elev[on_face].max() < -3.0  # all of it under a -3 deg cut
    stereo = np.where(on_face, z_depth, np.nan)
    pts = _stereo_points(cfg, p, rays, refined, stereo)
    assert len(pts) > 50
    assert np.allclose(pts[:, 0], 0.8, atol=0.05)
    # the refined depth alone loses it: every one of its points is the ground, dropped
    mono_pts = points_from_depth(refined, rays, ALT_M, cfg.corridor)
    assert len(mono_pts) == 0


def test_the_ground_matched_a_third_too_near_gives_no_point():
    cfg, p, rays, elev, bearing, refined = _setup()
    below = elev < -1.0
    # SGBM's error on the ground: every match 1/3 nearer than the truth (a gross mismatch, far
    # worse than the noise of a dense match) still leaves the point under the flight band
    stereo = np.where(below, refined / 1.5, np.nan)
    pts = _stereo_points(cfg, p, rays, refined, stereo)
    assert len(pts) == 0


