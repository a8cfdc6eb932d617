"""One frame set -> refined depth -> avoidance setpoint (paper §III-B, §IV, Algorithm 1).

Stages, timed separately like the paper's Table I: mono depth, stereo matching,
superpixels, scaling (reliable points + regression + filter), command. With one camera
missing there is no stereo: s and t are held and the command uses the remaining image.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from avoidance.calibration import (
    LEFT,
    RIGHT,
    RigCalibration,
    body_bearings,
    body_drop_per_depth,
    pixel_rays,
)
from avoidance.command import (
    HeadingController,
    ImageCommand,
    Setpoint,
    fuse,
    image_command,
    superpixel_set,
    wrap_pi,
)
from avoidance.config import StackConfig
from avoidance.corridor import CameraRays, CorridorPlanner, level_rotation, points_from_depth
from avoidance.evade import WalkerMemory
from avoidance.mono import MonoDepthEstimator
from avoidance.motion_stereo import (
    SweepParams,
    agreeing_depth,
    motion_depth_at_work_size,
    relative_camera_pose,
    rotation_ned_flu,
)
from avoidance.refine import ScaleOffsetFilter, UpdateResult, reliable_points, stereo_pixels
from avoidance.stereo import StereoDepth
from avoidance.superpixels import Superpixels
from avoidance.tracks import GatherTracker, MotionTracker, walker_states

log = logging.getLogger("avoidance")

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class StageTimes:
    mono_ms: float = 0.0
    stereo_ms: float = 0.0
    superpixels_ms: float = 0.0
    scaling_ms: float = 0.0
    command_ms: float = 0.0

    @property
    def total_ms(self) -> float:
        return self.mono_ms + self.stereo_ms + self.superpixels_ms + self.scaling_ms + self.command_ms


@dataclass(frozen=True)
class Perception:
    refined_m: dict[int, F32]
    stereo_m: dict[int, F32]
    commands: dict[int, ImageCommand]
    update: UpdateResult | None
    times: StageTimes
    labels: dict[int, tuple[NDArray[np.int32], int]] = field(default_factory=dict)  # superpixels, when computed
    #: the images whose superpixels nothing in the command needed (``Pipeline.view_labels``
    #: segments them when the view asks)
    deferred_rgb: Mapping[int, U8] | None = None


@dataclass(frozen=True)
class StepResult:
    setpoint: Setpoint
    delta_t: float
    delta_v: float
    p_coll_frame: float
    perception: Perception


class _Geometry:
    def __init__(self, calib: RigCalibration, cfg: StackConfig) -> None:
        self.calib = calib
        self.stereo = StereoDepth(calib, cfg.stereo)
        self.superpixels = Superpixels(cfg.superpixels, calib.image_width)
        self.bearings = {c: body_bearings(calib.camera(c), calib.image_width, calib.image_height) for c in (LEFT, RIGHT)}
        self.drop = {c: body_drop_per_depth(calib.camera(c), calib.image_width, calib.image_height) for c in (LEFT, RIGHT)}
        self.cam_up_m = {c: float(calib.camera(c).t_body_camera[2]) for c in (LEFT, RIGHT)}
        self.fov = {
            c: (math.radians(calib.camera(c).hfov_deg), math.radians(calib.camera(c).vfov_deg)) for c in (LEFT, RIGHT)
        }
        stride = max(1, int(round(calib.image_width / cfg.corridor.work_width_px)))
        self.rays = {
            c: CameraRays(
                (pixel_rays(calib.camera(c), calib.image_width, calib.image_height) @ calib.camera(c).R_body_camera.T)[
                    ::stride, ::stride
                ],
                np.asarray(calib.camera(c).t_body_camera, dtype=np.float64),
                stride,
            )
            for c in (LEFT, RIGHT)
        }
        #: half of the rig's total horizontal view (the outermost pixel bearing)
        self.view_half_rad = float(max(np.max(np.abs(self.bearings[c][0])) for c in (LEFT, RIGHT)))


def stereo_floor(refined: F32, stereo: F32, max_m: float, window_px: int, min_valid: float) -> F32:
    """Refined depth, lowered to the stereo depth where stereo is nearer, under ``max_m`` and
    dense: SGBM's stray matches come alone, a real surface fills its neighbourhood. Each pixel
    takes the median of the stereo depth around it (``window_px`` square, invalid pixels read
    as far, so holes never pull depth nearer) and counts only where at least ``min_valid`` of
    that window has a valid match."""
    valid = np.isfinite(stereo) & (stereo > 0)
    if not valid.any():
        return refined
    far = np.float32(2.0 * max_m)
    filled = np.where(valid, np.minimum(stereo, far), far).astype(np.float32)
    med = cv2.medianBlur(filled, window_px)  # OpenCV's float median takes 3 or 5
    share = cv2.blur(valid.astype(np.float32), (window_px, window_px), borderType=cv2.BORDER_CONSTANT)
    with np.errstate(invalid="ignore"):
        near = valid & (share >= min_valid) & (med < max_m) & ~(med >= refined)
    return np.where(near, med, refined).astype(np.float32)


class AvoidancePipeline:
    def __init__(self, calib: RigCalibration, cfg: StackConfig, mono: MonoDepthEstimator) -> None:
        self.cfg = cfg
        self.calib = calib
        self.mono = mono
        if cfg.mono.opencv_threads:
            cv2.setNumThreads(cfg.mono.opencv_threads)
        self.filter = ScaleOffsetFilter(cfg.refine)
        self.heading = HeadingController(cfg.avoid)
        self._geo: dict[tuple[int, int], _Geometry] = {(calib.image_width, calib.image_height): _Geometry(calib, cfg)}
        geo0 = self._geo[(calib.image_width, calib.image_height)]
        self.corridor: CorridorPlanner | None = (
            CorridorPlanner(cfg.corridor, cfg.avoid, geo0.view_half_rad) if cfg.avoid.law == "corridor" else None
        )
        self._stereo_prev_ne: F64 = np.zeros((0, 2))  # last frame's stereo points (NED), to confirm
        self.tracker: MotionTracker | GatherTracker = (
            GatherTracker(cfg.corridor) if cfg.corridor.track_filter == "gather" else MotionTracker(cfg.corridor))
        self.walker_memory = WalkerMemory(cfg.corridor.evade_coast_s)
        #: earlier frames for the motion depth: (t_ns, position NED, R_ned_flu, images)
        self._motion_hist: list[tuple[int, F64, F64, dict[int, U8]]] = []

    def _geometry(self, width: int, height: int) -> _Geometry:
        key = (width, height)
        if key not in self._geo:  # images at another resolution than the calibration file
            self._geo[key] = _Geometry(self.calib.scaled(width, height), self.cfg)
        return self._geo[key]

    def perceive(
        self,
        rgb: Mapping[int, U8],
        depth: Mapping[int, np.ndarray] | None,
        t_ns: int,
        altitude_m: float | None = None,
    ) -> Perception:
        """Refined depth and per-image commands; ``altitude_m`` (body origin above the
        ground) enables the ground rule (see ``superpixel_set``)."""
        if not rgb:
            return Perception({}, {}, {}, None, StageTimes())
        h, w = next(iter(rgb.values())).shape[:2]
        geo = self._geometry(w, h)
        t0 = time.perf_counter()
        mono = {c: np.asarray(d, dtype=np.float32) for c, d in self.mono.estimate(rgb, depth).items()}
        t1 = time.perf_counter()
        stereo: dict[int, F32] = {}
        if LEFT in rgb and RIGHT in rgb and self.cfg.refine.enabled:
            stereo = geo.stereo.compute(rgb[LEFT], rgb[RIGHT])
        t2 = time.perf_counter()
        # superpixels serve the refinement's reliable points (``refine.points: superpixels``)
        # and the paper's law; with pixel points and the corridor law only the view uses
        # them, and it segments them itself (``view_labels``)
        need_labels = self.corridor is None or (bool(stereo) and self.cfg.refine.points != "pixels")
        labels = {c: geo.superpixels.segment(rgb[c]) for c in rgb} if need_labels else {}
        deferred = rgb if bool(stereo) and not need_labels else None
        t3 = time.perf_counter()
        update: UpdateResult | None = None
        if stereo and self.cfg.refine.enabled:
            xs, ys = [], []
            for c in (LEFT, RIGHT):
                if self.cfg.refine.points == "pixels":
                    x, y = stereo_pixels(mono[c], stereo[c], self.cfg.refine)
                else:
                    lab, n = labels[c]
                    x, y = reliable_points(lab, n, mono[c], stereo[c], self.cfg.refine)
                xs.append(x)
                ys.append(y)
            update = self.filter.update(np.concatenate(xs), np.concatenate(ys), t_ns)
        refined = {c: self.filter.apply(mono[c]) for c in mono}
        t4 = time.perf_counter()
        cmds: dict[int, ImageCommand] = {}
        for c in rgb if self.corridor is None else ():
            lab, n = labels[c]
            u, v = geo.bearings[c]
            max_drop = None
            if altitude_m is not None and math.isfinite(altitude_m) and self.cfg.avoid.ground_margin_m > 0:
                max_drop = altitude_m + geo.cam_up_m[c] - self.cfg.avoid.ground_margin_m
            sp = superpixel_set(lab, n, refined[c], u, v, self.cfg.avoid.max_depth_m, geo.drop[c], max_drop)
            cmds[c] = image_command(sp, self.cfg.avoid, *geo.fov[c])
        t5 = time.perf_counter()
        ms = 1000.0
        times = StageTimes((t1 - t0) * ms, (t2 - t1) * ms, (t3 - t2) * ms, (t4 - t3) * ms, (t5 - t4) * ms)
        return Perception(refined, stereo, cmds, update, times, labels, deferred)

    def view_labels(self, per: Perception) -> None:
        """Segment the superpixels of a frame whose command did not need them, for its view
        (the view's weights image is made of them): the same labels as if computed then."""
        if per.deferred_rgb is None or per.labels:
            return
        rgb = per.deferred_rgb
        h, w = next(iter(rgb.values())).shape[:2]
        geo = self._geometry(w, h)
        per.labels.update({c: geo.superpixels.segment(rgb[c]) for c in rgb})

    def step(
        self,
        rgb: Mapping[int, U8],
        depth: Mapping[int, np.ndarray] | None,
        t_ns: int,
        position_ned_m: tuple[float, float, float],
        yaw_rad: float,
        goal_ne_m: tuple[float, float],
        velocity_ned_mps: tuple[float, float, float] | None = None,
        tilt_rad: tuple[float, float] | None = None,
    ) -> StepResult:
        """One frame set to a setpoint; ``velocity_ned_mps`` and ``tilt_rad`` (roll, pitch)
        are used by the corridor law when given."""
        per = self.perceive(rgb, depth, t_ns, -position_ned_m[2])
        t0 = time.perf_counter()
        if self.corridor is not None:
            vel = None if velocity_ned_mps is None else (velocity_ned_mps[0], velocity_ned_mps[1])
            sp, delta_t, delta_v, p_frame = self._corridor_step(per, position_ned_m, yaw_rad, goal_ne_m, t_ns, vel,
                                                                tilt_rad, rgb)
        else:
            delta_t, delta_v, p_frame = fuse(per.commands)
            sp = self.heading.step(delta_t, delta_v, p_frame, position_ned_m, yaw_rad, goal_ne_m, t_ns)
        extra = (time.perf_counter() - t0) * 1000.0
        times = StageTimes(
            per.times.mono_ms, per.times.stereo_ms, per.times.superpixels_ms, per.times.scaling_ms, per.times.command_ms + extra
        )
        per = Perception(per.refined_m, per.stereo_m, per.commands, per.update, times, per.labels, per.deferred_rgb)
        return StepResult(sp, delta_t, delta_v, p_frame, per)

    def _stereo_depth(self, per: Perception, cam: int, rays: CameraRays, level: F64 | None) -> F32 | None:
        """The stereo depth where stereo measured something nearer than the refined depth (in
        the overlap, up to ``corridor.stereo_max_m``, on rays at or above
        ``corridor.stereo_min_elevation_deg`` in the level frame), decimated like ``rays``;
        +inf elsewhere. None when there is nothing (or the option is off).

        The regression fixes one scale and offset for the whole image, and the network reads a
        wall or a trunk that fills the view too far away; stereo at 1-4 m is the better
        measurement there. Below the cut stereo is not used: there it mostly sees the ground.
        A lower cut lets it see the top of a beam just under the cameras, which the network
        reads as ground, while the band and ground rules of
        :func:`avoidance.corridor.points_from_depth` still drop the ground, even matched a third
        too near (tests/unit/avoidance/test_stereo_below_horizon.py); docs/stack.md ("fifth
        session") has what a -40 deg cut gave on held-out fields and why -3 stays."""
        d = per.refined_m[cam]
        st = per.stereo_m.get(cam)
        cc = self.cfg.corridor
        if st is None or cc.stereo_max_m <= 0 or st.shape != d.shape:
            return None
        return self._nearer_than_refined(d, st, cc.stereo_max_m, cc.stereo_min_elevation_deg, rays, level)

    def _nearer_than_refined(self, d: F32, measured: F32, max_m: float, min_elevation_deg: float,
                             rays: CameraRays, level: F64 | None) -> F32 | None:
        """Where a metric depth (the overlap's stereo, the motion depth) is nearer than the
        refined depth ``d``, dense and under ``max_m`` (:func:`stereo_floor`), on rays at or
        above ``min_elevation_deg`` in the level frame: that depth, decimated like ``rays``;
        +inf elsewhere; None where nothing is."""
        cc = self.cfg.corridor
        floor = stereo_floor(d, measured, max_m, cc.stereo_window_px, cc.stereo_min_valid)
        h, w = rays.rays_flu.shape[:2]
        sub_d = d[:: rays.stride, :: rays.stride][:h, :w]
        sub_f = floor[:: rays.stride, :: rays.stride][:h, :w]
        r = rays.rays_flu if level is None else rays.rays_flu @ level.T
        above = r[..., 2] >= math.tan(math.radians(min_elevation_deg)) * np.hypot(r[..., 0], r[..., 1])
        use = above & (sub_f < sub_d)
        if not use.any():
            return None
        return np.where(use, sub_f, np.inf).astype(np.float32)

    def _motion_depths(
        self,
        rgb: Mapping[int, U8] | None,
        refined: Mapping[int, F32],
        geo: _Geometry,
        position_ned_m: tuple[float, float, float],
        yaw_rad: float,
        tilt_rad: tuple[float, float] | None,
        t_ns: int,
        level: F64 | None,
    ) -> dict[int, F32]:
        """Per camera, the motion depth (avoidance/motion_stereo.py) where it measured something
        nearer than the refined depth, up to ``corridor.motion_stereo_max_m``, on rays at or above
        ``corridor.motion_min_elevation_deg``, decimated like the camera's rays; +inf elsewhere.
        Empty with the option off, with no earlier frame far enough and recent enough, or with a
        camera that is not pinhole. This frame joins the history."""
        cc = self.cfg.corridor
        if cc.motion_stereo_max_m <= 0 or not rgb:
            return {}
        roll, pitch = (0.0, 0.0) if tilt_rad is None else tilt_rad
        p_cur = np.asarray(position_ned_m, dtype=np.float64)
        r_cur = rotation_ned_flu(yaw_rad, roll, pitch)
        max_age_ns = int(cc.motion_max_age_s * 1e9)
        hist = [hh for hh in self._motion_hist if 0 < t_ns - hh[0] <= max_age_ns]
        self._motion_hist = [*hist, (t_ns, p_cur, r_cur, {c: np.array(im) for c, im in rgb.items()})]
        # the most recent earlier frame far enough away
        far_enough = [hh for hh in reversed(hist) if np.linalg.norm(p_cur - hh[1]) >= cc.motion_min_baseline_m]
        if not far_enough:
            return {}
        ref = far_enough[0]
        ref2 = None  # with motion_agree: a second earlier frame whose depth must agree
        if cc.motion_agree > 0:
            ref2 = far_enough[1] if len(far_enough) > 1 else next(
                (hh for hh in reversed(hist) if hh is not ref
                 and np.linalg.norm(p_cur - hh[1]) >= 0.4 * cc.motion_min_baseline_m), None)
            if ref2 is None:
                return {}
        params = SweepParams(n_planes=cc.motion_planes, min_parallax_px=cc.motion_min_parallax_px)
        out: dict[int, F32] = {}
        for c, img in rgb.items():
            cam = geo.calib.camera(c)
            prev = ref[3].get(c)
            if prev is None or prev.shape != img.shape or not cam.is_pinhole:
                continue
            r, t = relative_camera_pose(r_cur, p_cur, ref[2], ref[1], cam.R_body_camera, cam.t_body_camera)
            z = motion_depth_at_work_size(img, prev, cam.K, r, t, params, cc.motion_work_width_px)
            if ref2 is not None:
                prev2 = ref2[3].get(c)
                if prev2 is None or prev2.shape != img.shape:
                    continue
                r2, t2 = relative_camera_pose(r_cur, p_cur, ref2[2], ref2[1], cam.R_body_camera, cam.t_body_camera)
                z = agreeing_depth(z, motion_depth_at_work_size(img, prev2, cam.K, r2, t2, params,
                                                                cc.motion_work_width_px), cc.motion_agree)
            d = refined.get(c)
            if d is None or d.shape != z.shape:
                continue
            md = self._nearer_than_refined(d, z, cc.motion_stereo_max_m, cc.motion_min_elevation_deg, geo.rays[c],
                                           level)
            if md is not None:
                out[c] = md
        return out

    def _confirmed_stereo(self, pts_fr: F64, n: float, e: float, yaw: float) -> F64:
        """The stereo points that a stereo point of the previous frame confirms (within
        ``corridor.stereo_confirm_m`` in NED): a surface stays where it is from one frame to the
        next, SGBM's wrong matches do not (single-frame false obstacles stopped the vehicle
        in open forest)."""
        c, s = math.cos(yaw), math.sin(yaw)
        ne = np.stack([n + pts_fr[:, 0] * c - pts_fr[:, 1] * s, e + pts_fr[:, 0] * s + pts_fr[:, 1] * c], axis=1)
        prev, self._stereo_prev_ne = self._stereo_prev_ne, ne
        if len(ne) == 0 or len(prev) == 0:
            return np.zeros((0, 2))
        d2 = ((ne[:, None, :] - prev[None, :, :]) ** 2).sum(axis=2).min(axis=1)
        return pts_fr[d2 <= self.cfg.corridor.stereo_confirm_m**2]

    def _moving(self, pts_fr: F64, n: float, e: float, yaw: float, t_ns: int,
                velocity_ne_mps: tuple[float, float] | None) -> tuple[F64, F64] | None:
        """This frame's moving obstacle points and their velocities (body frame,
        forward/right; avoidance/tracks.py), or None with ``corridor.predict_s`` 0 (the
        tracker still runs, for the walkers, with ``corridor.evade_s`` > 0)."""
        if self.cfg.corridor.predict_s <= 0 and self.cfg.corridor.evade_s <= 0:
            return None
        c, s = math.cos(yaw), math.sin(yaw)
        ne = np.stack([n + pts_fr[:, 0] * c - pts_fr[:, 1] * s, e + pts_fr[:, 0] * s + pts_fr[:, 1] * c], axis=1)
        view = None if self.corridor is None else (yaw, self.corridor.view_half_rad)
        if isinstance(self.tracker, GatherTracker):
            self.tracker.update(ne, (n, e), t_ns, velocity_ne_mps, view)
        else:
            self.tracker.update(ne, (n, e), t_ns, velocity_ne_mps)
        if self.cfg.corridor.predict_s <= 0:
            return None  # the tracker serves the walkers (evade_s) only
        p_ne, v_ne = self.tracker.moving_points()
        if log.isEnabledFor(logging.DEBUG):
            for cen, v_track in self.tracker.moving_tracks():
                log.debug("corridor moving t=%.2f at ne=(%.2f,%.2f) v=(%.2f,%.2f)", t_ns * 1e-9, *cen, *v_track)
        if not len(p_ne):
            return None
        dn, de = p_ne[:, 0] - n, p_ne[:, 1] - e
        body = np.stack([dn * c + de * s, -dn * s + de * c], axis=1)
        vel = np.stack([v_ne[:, 0] * c + v_ne[:, 1] * s, -v_ne[:, 0] * s + v_ne[:, 1] * c], axis=1)
        return body, vel

    def _walkers(self, n: float, e: float, yaw: float, t_ns: int) -> tuple[F64, F64] | None:
        """``corridor.evade_s``: the tracked walkers (and those lost for less than
        ``evade_coast_s``), centres and velocities in the body frame; None when off."""
        if self.cfg.corridor.evade_s <= 0:
            return None
        cc = self.cfg.corridor
        states = self.tracker.moving_states()
        tracks = walker_states(states, (n, e), cc)
        if log.isEnabledFor(logging.DEBUG):
            for _t0, c0, v0, fits in states:
                log.debug("corridor track t=%.2f at ne=(%.2f,%.2f) v=(%.2f,%.2f) fits=%d", t_ns * 1e-9, *c0, *v0, fits)
        c_ne, v_ne = self.walker_memory.update(tracks, t_ns)
        if log.isEnabledFor(logging.DEBUG):
            for cen, vel in zip(c_ne, v_ne, strict=True):
                log.debug("corridor walker t=%.2f at ne=(%.2f,%.2f) v=(%.2f,%.2f)", t_ns * 1e-9, *cen, *vel)
        if not len(c_ne):
            return None
        c, s = math.cos(yaw), math.sin(yaw)
        dn, de = c_ne[:, 0] - n, c_ne[:, 1] - e
        body = np.stack([dn * c + de * s, -dn * s + de * c], axis=1)
        vel_b = np.stack([v_ne[:, 0] * c + v_ne[:, 1] * s, -v_ne[:, 0] * s + v_ne[:, 1] * c], axis=1)
        return body, vel_b

    def _corridor_step(
        self,
        per: Perception,
        position_ned_m: tuple[float, float, float],
        yaw_rad: float,
        goal_ne_m: tuple[float, float],
        t_ns: int,
        velocity_ne_mps: tuple[float, float] | None,
        tilt_rad: tuple[float, float] | None,
        rgb: Mapping[int, U8] | None = None,
    ) -> tuple[Setpoint, float, float, float]:
        """The corridor law (avoidance/corridor.py) on the refined depth, plus the altitude
        hold and the goal test shared with the paper's law."""
        assert self.corridor is not None
        av = self.cfg.avoid
        n, e, dn = position_ned_m
        alt = -dn
        if per.refined_m:
            h, w = next(iter(per.refined_m.values())).shape[:2]
            geo = self._geometry(w, h)
            level = None if tilt_rad is None else level_rotation(*tilt_rad)
            cams = list(per.refined_m)
            pts = np.concatenate(
                [points_from_depth(per.refined_m[c], geo.rays[c], alt, self.cfg.corridor, level) for c in cams]
            )
            st_pts = []
            for c in cams:
                sd = self._stereo_depth(per, c, geo.rays[c], level)
                if sd is not None:
                    rays1 = CameraRays(geo.rays[c].rays_flu, geo.rays[c].origin_flu_m, 1)
                    st_pts.append(points_from_depth(sd, rays1, alt, self.cfg.corridor, level))
            for c, md in self._motion_depths(rgb, per.refined_m, geo, position_ned_m, yaw_rad, tilt_rad, t_ns, level).items():
                rays1 = CameraRays(geo.rays[c].rays_flu, geo.rays[c].origin_flu_m, 1)
                mp = points_from_depth(md, rays1, alt, self.cfg.corridor, level)
                st_pts.append(mp)
                if log.isEnabledFor(logging.DEBUG) and len(mp):
                    near = mp[np.argsort(np.hypot(mp[:, 0], mp[:, 1]))[:3]]
                    log.debug("corridor motion cam=%d points=%d nearest (fwd, right) m: %s", c, len(mp),
                              np.round(near, 2).tolist())
            n_mono = len(pts)
            if self.cfg.corridor.stereo_max_m > 0:
                conf = self._confirmed_stereo(np.concatenate(st_pts) if st_pts else np.zeros((0, 2)), n, e, yaw_rad)
                if len(conf):
                    pts = np.concatenate([pts, conf])
            is_stereo = np.arange(len(pts)) >= n_mono
        else:
            pts = np.zeros((0, 2))
            is_stereo = np.zeros(0, dtype=bool)
        moving = self._moving(pts, n, e, yaw_rad, t_ns, velocity_ne_mps)
        if moving is not None and not self.cfg.corridor.track_static_copy:
            still = ~self.tracker.moving_mask
            pts, is_stereo = pts[still], is_stereo[still]  # met where they will be only (and not remembered)
        walkers = self._walkers(n, e, yaw_rad, t_ns)
        cmd = self.corridor.step(pts, (n, e), yaw_rad, goal_ne_m, t_ns, velocity_ne_mps, moving, is_stereo, walkers)
        if log.isEnabledFor(logging.DEBUG) and pts.size:
            order = np.argsort(np.hypot(pts[:, 0], pts[:, 1]))[:4]
            log.debug("corridor nearest points (fwd, right) m: %s", np.round(pts[order], 2).tolist())
        if log.isEnabledFor(logging.DEBUG):
            log.debug(
                "corridor t=%.2f ne=(%.2f,%.2f) yaw=%.1f chosen=%.1f course=%.1f v=%.2f free=%.2f p=%.2f "
                "blocked=%s pts=%d s=%.3f t=%.3f",
                t_ns * 1e-9, n, e, math.degrees(yaw_rad), math.degrees(cmd.chosen_rad), math.degrees(cmd.course_rad),
                cmd.speed_mps, cmd.free_m, cmd.p_coll, cmd.blocked, cmd.n_points, self.filter.scale, self.filter.offset_m,
            )
        dist = math.hypot(goal_ne_m[0] - n, goal_ne_m[1] - e)
        at_goal = dist <= av.goal_threshold_m
        v = 0.0 if at_goal else cmd.speed_mps
        vz_up = float(np.clip(av.altitude_gain * (av.altitude_m - alt), -av.vz_max_mps, av.vz_max_mps))
        course, motion = cmd.course_rad, cmd.velocity_course_rad
        sp = Setpoint(v * math.cos(motion), v * math.sin(motion), -vz_up, course, v, cmd.p_coll, at_goal)
        delta_t = float(np.clip(wrap_pi(course - yaw_rad) / math.radians(av.max_steer_deg), -1.0, 1.0))
        return sp, delta_t, 0.0, cmd.p_coll
