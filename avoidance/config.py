"""Typed configuration of the stack (YAML -> pydantic, unknown keys rejected).

Defaults are in ``fixtures/avoidance/default.yaml``; every block below documents its keys
with units. The paper (Cho et al.) gives no numbers for d_c, G_a, G_c, V_max, the update
threshold n or the filter time constant: the defaults here are our choices, tuned on the
simulated rig (see docs/stack.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from avoidance.configfile import read_yaml, validate_model
from avoidance.errors import ConfigError

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "fixtures" / "avoidance" / "default.yaml"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class OracleConfig(_Strict):
    """The depth oracle: ground truth distorted by d_hat = (d - offset) / scale + noise."""

    scale: float = Field(default=1.7, gt=0.0, description="unknown scale s the refinement must recover")
    offset_m: float = Field(default=0.6, description="unknown offset t (metres)")
    noise_rel: float = Field(default=0.02, ge=0.0, le=1.0, description="multiplicative noise std")
    outlier_fraction: float = Field(default=0.0, ge=0.0, le=1.0, description="pixels replaced by junk")


class MonoConfig(_Strict):
    """Where mono depth comes from: the CNN (run by torch or ONNX Runtime) or the depth oracle."""

    estimator: Literal["oracle", "cnn"] = "oracle"
    weights: Path | None = Field(default=None, description="CNN weights (None: the package default)")
    backend: Literal["torch", "onnx"] = Field(
        default="torch",
        description=(
            "what runs the CNN: torch, or ONNX Runtime (the flying config's; the network is "
            "exported from the weights at start and cached; same pre/post-processing, float32)"
        ),
    )
    onnx_cache_dir: Path | None = Field(
        default=None,
        description="cache of the exported network (None: $XDG_CACHE_HOME/wide-stereo-hil/depthnet-onnx)",
    )
    cnn_threads: int = Field(
        default=1, ge=1, le=64,
        description=(
            "threads of the CNN (torch's, or ONNX Runtime's intra-op threads), fixed so results do not "
            "depend on OMP_NUM_THREADS (determinism); "
            "1 is the fastest in the loop on 2 cores, where the harness (or a second flight) needs the other"
        ),
    )
    opencv_threads: int = Field(
        default=1, ge=0, le=64,
        description="OpenCV threads of stereo and superpixels (cv2.setNumThreads; 0 = OpenCV's default)",
    )
    oracle: OracleConfig = OracleConfig()


class StereoConfig(_Strict):
    """StereoSGBM on the rectified overlap strip."""

    num_disparities: int = Field(default=64, ge=16, multiple_of=16)
    block_size: int = Field(default=5, ge=1, le=11)
    uniqueness_ratio: int = Field(default=10, ge=0, le=100)
    speckle_window: int = Field(default=50, ge=0)
    speckle_range: int = Field(default=2, ge=0)
    mode: Literal["sgbm", "hh", "3way", "hh4"] = "3way"
    min_disparity_px: float = Field(default=1.0, gt=0.0, description="smaller disparities are invalid")
    overlap_margin_deg: float = Field(default=2.0, ge=0.0, description="strip extends past the overlap")
    rect_scale: float = Field(
        default=2.0, gt=0.0, le=4.0, description="rectified focal / camera focal (fights SGBM pixel locking)"
    )
    rect_vscale: float = Field(default=0.5, gt=0.0, le=4.0, description="vertical focal of the strip / camera's")
    min_texture: float = Field(
        default=0.0, ge=0.0, description="mean |grey gradient| per px over the window below which stereo is dropped"
    )

    @model_validator(mode="after")
    def _odd_block(self) -> StereoConfig:
        if self.block_size % 2 == 0:
            raise ValueError("block_size must be odd")
        return self


class SuperpixelConfig(_Strict):
    backend: Literal["opencv_slico", "skimage"] = "opencv_slico"
    region_size_px: int = Field(default=16, ge=4, description="SLICO region size at 320x240 (scaled)")
    iterations: int = Field(default=3, ge=1, le=20)
    downscale: int = Field(default=2, ge=1, le=8, description="segment (and aggregate) at 1/downscale")
    compactness: float = Field(default=10.0, gt=0.0, description="skimage compactness / SLIC ruler")


class RefineConfig(_Strict):
    """Eq. (3) and the update rule."""

    enabled: bool = Field(default=True, description="false: s, t stay at their initial values (perfect oracle)")
    min_points: int = Field(default=8, ge=2, description="update threshold n (reliable superpixels)")
    time_constant_s: float = Field(default=0.3, ge=0.0, description="first-order filter on s, t")
    min_coverage: float = Field(default=0.4, gt=0.0, le=1.0, description="valid stereo pixel fraction")
    max_rel_spread: float = Field(default=0.05, gt=0.0, description="std/mean of stereo depth in a superpixel")
    outlier_rel: float = Field(default=0.5, gt=0.0, description="mono/stereo disagreement rejection")
    max_depth_m: float = Field(default=10.0, gt=0.0, description="stereo points beyond are not used")
    min_r2: float = Field(default=0.0, ge=0.0, le=1.0, description="skip the update when the fit's R^2 is lower")
    weight_power: float = Field(
        default=4.0, ge=0.0, le=4.0,
        description="least-squares weights 1/max(d, weight_ref_m)^p (d: the seed line's depth); 0 = the paper's OLS",
    )
    weight_ref_m: float = Field(default=3.0, gt=0.0, description="points nearer than this weigh the same")
    scale_bounds: tuple[float, float] = (1e-3, 1e3)
    offset_bounds_m: tuple[float, float] = (-100.0, 100.0)
    initial_scale: float = 1.0
    initial_offset_m: float = 0.0
    start_from_initial: bool = Field(
        default=False,
        description="true: the filter starts at (initial_scale, initial_offset_m) and the first accepted fit "
        "moves it by one frame's share; false: the first accepted fit replaces it (the paper)",
    )
    points: Literal["superpixels", "pixels"] = Field(
        default="superpixels",
        description="superpixels: one point per reliable superpixel (the paper); pixels: every stereo pixel",
    )
    model: Literal["affine", "scale"] = Field(
        default="affine",
        description="affine: d = s d_hat + t (eq. 3); scale: s only, t held (robust median of log ratios)",
    )

    @model_validator(mode="after")
    def _pixels_need_scale(self) -> RefineConfig:
        if self.points == "pixels" and self.model != "scale":
            raise ValueError("points: pixels needs model: scale (the affine fit's Theil-Sen seed is O(n^2) in points)")
        return self


class AvoidConfig(_Strict):
    """Eqs. (4)-(6) and Algorithm 1, or the corridor law (shared keys: speeds, goal, altitude)."""

    law: Literal["paper", "corridor"] = Field(
        default="paper",
        description="paper: eqs. (4)-(6) + Algorithm 1; corridor: free distance along headings (avoidance/corridor.py)",
    )
    d_c_m: float = Field(default=3.0, gt=0.0, description="critical depth of eq. (5)")
    g_a: float = Field(default=1.5, gt=0.0, description="steering shaping gain of eq. (6)")
    g_c: float = Field(default=1.0, ge=0.0, description="collision gain of Algorithm 1")
    v_max_mps: float = Field(default=2.0, gt=0.0)
    weight_fov_scale: float = Field(
        default=1.0, gt=0.0, le=4.0, description="W = exp(-(u/(scale*HFOV))^2): 1 = the paper's weights"
    )
    steer_mass_gain: float = Field(
        default=1.0, gt=0.0, description="gain on the normalised signed near mass before eq. (6) (docs/stack.md)"
    )
    max_steer_deg: float = Field(default=60.0, gt=0.0, le=180.0, description="|delta| = 1 means this")
    vz_max_mps: float = Field(default=0.8, ge=0.0, description="vertical speed at |delta_v| = 1")
    altitude_m: float = Field(default=2.5, gt=0.0, description="flight and take-off altitude above home")
    altitude_gain: float = Field(default=0.8, ge=0.0, description="1/s, altitude hold")
    goal_threshold_m: float = Field(default=1.0, gt=0.0)
    arrival_radius_m: float = Field(
        default=0.0, ge=0.0, description="nearer the goal than this, fly toward it, not along the heading (0: off)"
    )
    arrival_gain_per_s: float = Field(
        default=0.0, ge=0.0, description="v_d <= this x distance to the goal (arrival; 0: off, docs/stack.md)"
    )
    p_coll_keep: float = Field(default=0.7, ge=0.0, lt=1.0, description="Algorithm 1's 0.7")
    heading_keep: float = Field(default=0.7, ge=0.0, lt=1.0, description="Algorithm 1's 0.7")
    w_time_decay_per_s: float = Field(default=0.05, ge=0.0, description="Algorithm 1's 0.05")
    blocked_p_coll: float = Field(
        default=1.01, gt=0.0, description="smoothed p_coll from which the avoidance alone steers (> 1: off)"
    )
    small_angle_deg: float = Field(default=10.0, gt=0.0, description="get-weight: below -> w = 0.5")
    full_weight_deg: float = Field(default=20.0, gt=0.0, description="get-weight: w = |delta|/this")
    max_depth_m: float = Field(default=50.0, gt=0.0, description="invalid depth counts as this")
    ground_margin_m: float = Field(
        default=0.0, ge=0.0, description="superpixels lower than this above the ground are the ground (0: off)"
    )


class CorridorConfig(_Strict):
    """The corridor law (``avoid.law: corridor``; avoidance/corridor.py explains each key)."""

    comfort_radius_m: float = Field(default=0.8, gt=0.0, description="half-width of the comfortable corridor")
    comfort_cost: float = Field(default=0.35, ge=0.0, description="cost (rad) of a heading whose comfortable corridor is not free")
    radius_m: float = Field(default=0.55, gt=0.0, description="half-width of the swept corridor (vehicle radius + margin)")
    min_radius_m: float = Field(default=0.45, gt=0.0, description="squeeze half-width, used when no heading fits radius_m")
    band_m: float = Field(default=0.6, gt=0.0, description="points within this height of the vehicle can be hit")
    ground_clearance_m: float = Field(default=0.5, ge=0.0, description="points lower above the ground are the ground")
    max_range_m: float = Field(default=20.0, gt=0.0, description="farther points are ignored")
    min_depth_m: float = Field(default=0.1, gt=0.0, description="refined depth <= 0 counts as this (near)")
    points_per_column: int = Field(default=3, ge=1, le=64, description="nearest points kept per image column")
    work_width_px: int = Field(default=160, ge=16, description="columns per image used (decimation above)")
    block_k: int = Field(default=2, ge=1, description="points needed to block a corridor")
    lookahead_m: float = Field(default=8.0, gt=0.0, description="free distance is capped here")
    required_free_m: float = Field(default=3.0, gt=0.0, description="a heading is feasible with this much free (or the goal distance)")
    blocked_free_m: float = Field(default=0.8, ge=0.0, description="no heading this free: blocked, stop and turn")
    retreat_mps: float = Field(default=0.3, ge=0.0, description="blocked and nearer than radius_m: back off at this speed")
    recover_turn_deg: float = Field(default=45.0, gt=0.0, le=90.0, description="yaw step while blocked")
    switch_cost: float = Field(default=0.5, ge=0.0, description="cost per radian away from the previous course")
    heading_step_deg: float = Field(default=2.0, gt=0.0, le=20.0, description="candidate heading grid")
    view_margin_deg: float = Field(default=8.0, ge=0.0, description="candidates stop this far inside the view's edges")
    yaw_rate_max_dps: float = Field(default=90.0, gt=0.0, description="commanded course rate limit")
    motion_view_deg: float = Field(
        default=0.0, ge=0.0, le=90.0,
        description="the velocity's direction is kept within this angle of the vehicle's present nose, and the "
                    "speed is the one that the free distance along that direction allows; the yaw setpoint stays "
                    "the course (the autopilot turns the nose at MPC_YAWRAUTO_MAX, 45 deg/s, while the course may "
                    "turn at yaw_rate_max_dps: the velocity would run ahead of the nose, toward the side the "
                    "cameras do not see yet); 0 = off")
    turn_slow_deg: float = Field(
        default=0.0, ge=0.0, lt=90.0,
        description="the speed is scaled down while the commanded velocity, or the actual one above 0.3 m/s, "
                    "points more than this far from the vehicle's present nose: linearly to 0 at turn_stop_deg, so "
                    "the vehicle turns where it stands instead of sliding toward a side the cameras do not see "
                    "(the nose turns at MPC_YAWRAUTO_MAX, 45 deg/s, behind a course that turns at "
                    "yaw_rate_max_dps); not while blocked; 0 = off")
    turn_stop_deg: float = Field(default=45.0, gt=0.0, le=180.0, description="see turn_slow_deg")
    stop_brake_gain: float = Field(
        default=0.0, ge=0.0, le=2.0,
        description="the law stops (blocked, or a commanded speed below stop_brake_below_mps) while the vehicle "
                    "still moves faster than stop_brake_min_mps: the velocity command adds the vehicle's own "
                    "velocity times this, reversed, so PX4's velocity loop brakes (1 + gain) times as hard and "
                    "unwinds the integrator that holds the cruise's drag compensation (a zero setpoint lets the "
                    "vehicle drift 0.5-0.8 m into the trunk it stopped beside); 0 = off")
    stop_brake_min_mps: float = Field(default=0.2, ge=0.0, description="see stop_brake_gain")
    stop_brake_below_mps: float = Field(default=0.2, ge=0.0, description="see stop_brake_gain")
    brake_tau_s: float = Field(default=0.6, gt=0.0, description="velocity decay time constant when braking (1/MPC_XY_VEL_P_ACC)")
    reaction_s: float = Field(default=0.3, ge=0.0, description="frame period + latency + control lag before braking")
    stop_margin_m: float = Field(default=0.6, ge=0.0, description="free distance kept when braking")
    brake_from_actual: bool = Field(
        default=False, description="faster than the free distance allows: command 2*safe - speed (brake harder)"
    )
    stereo_max_m: float = Field(default=0.0, ge=0.0, description="stereo nearer than this and than refined depth wins (0: off)")
    stereo_window_px: Literal[3, 5] = Field(default=5, description="neighbourhood (px) of the stereo median")
    stereo_min_valid: float = Field(default=0.6, ge=0.0, le=1.0, description="share of valid matches it needs")
    stereo_confirm_m: float = Field(
        default=0.3, ge=0.0, description="a stereo point counts when last frame's had one this near (NED)"
    )
    stereo_min_elevation_deg: float = Field(
        default=-3.0, ge=-90.0, le=90.0, description="stereo counts on rays at or above this elevation (level frame)"
    )
    motion_stereo_max_m: float = Field(
        default=0.0, ge=0.0,
        description="depth from the vehicle's own motion (avoidance/motion_stereo.py: one camera, an earlier frame, "
                    "the estimated pose between them) nearer than this and than the refined depth wins, as stereo "
                    "does in the overlap; 0 = off")
    motion_min_baseline_m: float = Field(default=0.25, gt=0.0, description="the earlier frame is at least this far away")
    motion_max_age_s: float = Field(default=0.6, gt=0.0, description="and at most this old")
    motion_min_elevation_deg: float = Field(
        default=-60.0, ge=-90.0, le=90.0, description="motion depth counts on rays at or above this elevation (level frame)"
    )
    motion_planes: int = Field(default=48, ge=8, le=256, description="depths of the plane sweep (uniform in 1/z, 0.3-8 m)")
    motion_min_parallax_px: float = Field(default=4.0, gt=0.0, description="a pixel must move this far across the sweep")
    motion_work_width_px: int = Field(default=160, ge=32, description="frames wider are swept shrunk to about this width")
    motion_agree: float = Field(
        default=0.0, ge=0.0, lt=1.0,
        description="motion depth counts only where a second sweep, against another earlier frame, agrees within "
                    "this share (wrong matches land elsewhere from another baseline); 0 = one sweep")
    predict_s: float = Field(default=0.0, ge=0.0, description="moving obstacles are met where they will be, this far ahead (0: off)")
    evade_s: float = Field(
        default=0.0, ge=0.0,
        description="> 0: the commanded velocity is checked against the tracked walkers this far ahead, with the "
                    "vehicle's dynamics, and replaced by the nearest velocity that keeps them clear "
                    "(avoidance/evade.py; runs the tracker, whatever predict_s); 0 = off")
    evade_margin_m: float = Field(default=0.3, ge=0.0, description="clearance kept beyond both radii")
    evade_margin_growth_mps: float = Field(default=0.15, ge=0.0, description="and this much more per second ahead (the walker's velocity error)")
    evade_walker_radius_m: float = Field(default=0.35, gt=0.0, description="a walker's radius about its track's centre")
    evade_min_fits: int = Field(default=2, ge=1, description="a moving track is a walker after this many fast velocity fits in a row")
    evade_max_speed_mps: float = Field(default=2.2, gt=0.0, description="faster tracks are not walkers (range noise on a static face)")
    evade_min_cross_mps: float = Field(
        default=0.0, ge=0.0,
        description="a walker must move at least this fast across the line of sight from the vehicle: the network's "
                    "range noise moves a static face along it (m/s; 0 = off)")
    evade_clear_gain: float = Field(default=0.0, ge=0.0, description="among velocities that keep the walkers clear: each metre of clearance beyond the margin (up to 1 m) is worth this much deviation from the command (m/s)")
    evade_speed_error: float = Field(
        default=0.0, ge=0.0, lt=1.0,
        description="a walker may be this share faster or slower than its track says: the clearance holds for "
                    "each (avoidance/evade.py velocity_hypotheses); 0 = the track's speed only")
    evade_heading_error_deg: float = Field(
        default=0.0, ge=0.0, le=90.0,
        description="and it may walk this far to either side of its track's direction; 0 = that direction only")
    evade_coast_s: float = Field(default=1.5, ge=0.0, description="a walker the tracker lost is kept this long, walking on")
    evade_blind_free_m: float = Field(default=2.0, gt=0.0, description="free distance granted, at most, along bearings outside the view (remembered points still count)")
    moving_slow_mps: float = Field(
        default=0.0, ge=0.0,
        description="with predict_s > 0: at most this speed while a moving obstacle is within moving_slow_range_m "
                    "and not behind (the tracker reads walkers better from a slow vehicle, and it stops sooner); 0 = off")
    moving_slow_range_m: float = Field(default=6.0, gt=0.0, description="see moving_slow_mps")
    repel_range_m: float = Field(
        default=0.0, ge=0.0,
        description="while flying (not blocked), a surface nearer than this to the vehicle's centre, in any "
                    "direction, pushes it away at up to repel_mps (the seen face of a trunk passed beside is "
                    "farther than its side, and the vehicle drifts off its commanded course at low speed); 0 = off")
    repel_mps: float = Field(default=0.3, ge=0.0, description="the push at the vehicle's own radius (0.35 m); linear to 0 at repel_range_m")
    track_filter: Literal["slope", "gather"] = Field(
        default="slope",
        description="slope: segments continue tracks, velocity = the centroids' slope over track_window_s; "
                    "gather: each track gathers the points near its Kalman prediction (avoidance/tracks.py)")
    track_gather_m: float = Field(default=0.5, gt=0.0, description="gather: a track's points lie this near its prediction")
    track_min_points: int = Field(default=5, ge=1, description="gather: points a track (or a new one) needs in a frame")
    track_accel_psd: float = Field(default=0.1, gt=0.0, description="gather: the filter's acceleration noise (m²/s³)")
    track_range_sigma_m: float = Field(default=0.15, gt=0.0, description="gather: range noise of a centroid")
    track_range_sigma_rel: float = Field(default=0.05, ge=0.0, description="gather: and this share of the range more")
    track_bearing_sigma_deg: float = Field(default=1.5, gt=0.0, description="gather: bearing noise of a centroid")
    track_bin_deg: float = Field(default=2.0, gt=0.0, le=30.0, description="bearing bins of the obstacle segments")
    track_range_m: float = Field(default=8.0, gt=0.0, description="farther points are not tracked")
    track_max_extent_m: float = Field(default=1.2, gt=0.0, description="wider segments are not tracked")
    track_edge_deg: float = Field(
        default=0.0, ge=0.0,
        description="gather, > 0: a track with a point within this of the view's edge makes no fast fit that frame "
                    "(the edge cuts what is seen of it, and the centroid slides with the cut); 0 = off")
    track_wide_m: float = Field(
        default=0.0, ge=0.0,
        description="gather, > 0: a track whose points lie in a segment wider than this makes no fast fit that frame "
                    "(the centroid of a beam, overhang or wall slides with the part of it the gather takes, not with "
                    "it); 0 = off")
    track_width_jump_m: float = Field(default=0.25, gt=0.0, description="a segment this much wider or narrower starts its track again")
    track_gate_m: float = Field(default=0.6, gt=0.0, description="a segment continues a track predicted this near")
    track_window_s: float = Field(default=1.0, gt=0.0, description="velocity: slope of the centroids over this window")
    track_min_hits: int = Field(default=4, ge=3, description="centroids a velocity needs")
    track_min_speed_mps: float = Field(default=0.6, ge=0.0, description="slower tracks count as static")
    track_scale_error: float = Field(default=0.3, ge=0.0, lt=1.0, description="range scale error a static object may show")
    track_persist: int = Field(default=2, ge=1, description="consecutive fast fits before a track counts as moving")
    track_static_copy: bool = Field(
        default=True, description="a moving track's points also block where they are now, as static points "
        "(false: only where they will be, so the vehicle may pass behind a walker)")
    route_cell_m: float = Field(
        default=0.0, ge=0.0,
        description="> 0: every obstacle point is kept in an occupancy grid of cells this size (NED, the flight "
                    "band), and the law steers for the shortest path to the goal on it instead of the goal's "
                    "bearing (avoidance/routemap.py; see route_goal_first); 0 = off (off by default: it failed "
                    "its held-out gates, docs/stack.md, twenty-fourth session)")
    route_margin_m: float = Field(default=16.0, gt=0.0, description="the grid covers the start-goal box grown by this")
    route_hits: float = Field(default=3.0, gt=0.0, description="a cell with this score is occupied")
    route_hit_cap: float = Field(default=10.0, gt=0.0, description="a cell's score is capped here")
    route_clear: float = Field(default=2.0, ge=0.0, description="score lost per frame that sees through the cell")
    route_radius_m: float = Field(default=0.45, gt=0.0, description="occupied cells are grown by this (impassable)")
    route_soft_m: float = Field(default=1.0, ge=0.0, description="and cost more up to this far beyond")
    route_soft_cost: float = Field(default=3.0, ge=0.0, description="a cell at the grown edge costs 1 + this (a free cell 1), linearly less out to route_soft_m")
    route_lookahead_m: float = Field(default=3.0, gt=0.0, description="the route bearing points this far along the path")
    route_goal_first: bool = Field(
        default=True,
        description="with a route: the goal's own bearing is flown whenever it is in view and feasible; the route "
                    "only picks the way round when it is not (false: the route is always followed)")
    route_turn_deg: float = Field(
        default=60.0, ge=0.0, le=180.0,
        description="with a route: when its bearing is more than this off the nose, stop and turn to it (the "
                    "cameras see the way before the law judges it); 0 = off")
    route_range_m: float = Field(default=6.0, gt=0.0, description="farther points do not enter the grid")
    memory_s: float = Field(default=1.5, ge=0.0, description="remembered points (blind sides only)")
    memory_near_m: float = Field(default=0.3, ge=0.0, description="remembered points nearer are kept even in view")
    memory_keep_near_m: float = Field(
        default=0.0, ge=0.0,
        description="remembered points on the blind sides nearer than this (from where the vehicle is now) are kept "
                    "up to memory_keep_near_s instead of memory_s: a wall end or trunk passed beside the vehicle "
                    "is still known when a turn of more than memory_s brings the vehicle back to it; 0 = off")
    memory_keep_near_s: float = Field(default=6.0, ge=0.0, description="see memory_keep_near_m")
    memory_edge_deg: float = Field(
        default=0.0, ge=0.0,
        description="remembered points within memory_edge_range_m in the outer band of this width at each side of "
                    "the view are kept (the network reads near surfaces there far); 0 = off")
    memory_edge_range_m: float = Field(default=1.5, ge=0.0, description="see memory_edge_deg")
    memory_sticky_m: float = Field(
        default=0.0, ge=0.0,
        description="a remembered point nearer than this, in a cell the last frames saw in at least "
                    "memory_sticky_frames of them, is kept until memory_s even in view (a static obstacle does "
                    "not vanish when it comes near; the network loses a beam under the cameras there); 0 = off")
    memory_sticky_frames: int = Field(default=3, ge=1, description="see memory_sticky_m")
    memory_sticky_cell_m: float = Field(default=0.25, gt=0.0, description="see memory_sticky_m")
    memory_stereo_range_m: float = Field(
        default=0.0, ge=0.0,
        description="remembered confirmed-stereo points nearer than this are kept until memory_s even in view "
                    "(below the stereo cut or beside the overlap only the network sees them); 0 = off")

    @model_validator(mode="after")
    def _radii(self) -> CorridorConfig:
        if not self.min_radius_m <= self.radius_m <= self.comfort_radius_m:
            raise ValueError("radii must satisfy min_radius_m <= radius_m <= comfort_radius_m")
        if self.turn_slow_deg > 0 and not self.turn_stop_deg > self.turn_slow_deg:
            raise ValueError("turn_stop_deg must be greater than turn_slow_deg when turn_slow_deg > 0")
        return self


class HealthConfig(_Strict):
    """Degraded operation: when a camera's images count as dropped, and how long both may be."""

    dropout_timeout_s: float = Field(default=0.5, gt=0.0, description="both cameras bad longer -> critical")
    sync_tolerance_ms: float = Field(default=5.0, ge=0.0)
    garbage_min_std: float = Field(default=2.0, ge=0.0, description="grey std below: constant frame")
    garbage_min_autocorr: float = Field(default=0.3, description="neighbour correlation below: noise")


class MavlinkConfig(_Strict):
    source_system: int = Field(default=1, ge=1, le=255)
    source_component: int = Field(default=196, ge=1, le=255)
    heartbeat_period_s: float = Field(default=1.0, gt=0.0, description="capture time")
    autopilot_timeout_s: float = Field(default=30.0, gt=0.0, description="wall")
    command_ack_timeout_s: float = Field(default=30.0, gt=0.0, description="wall, generous on purpose")
    camera_startup_timeout_s: float = Field(default=30.0, gt=0.0, description="wall")
    estimate_timeout_s: float = Field(default=30.0, gt=0.0, description="capture time")
    takeoff_timeout_s: float = Field(default=30.0, gt=0.0, description="capture time")
    land_timeout_s: float = Field(default=60.0, gt=0.0, description="capture time")
    offboard_warmup_s: float = Field(default=0.5, ge=0.0, description="setpoints streamed before OFFBOARD")
    telemetry_drain_ms: float = Field(default=50.0, ge=0.0, description="wall")


class StackConfig(_Strict):
    calibration: Path | None = Field(default=None, description="rig calibration YAML")
    mono: MonoConfig = MonoConfig()
    stereo: StereoConfig = StereoConfig()
    superpixels: SuperpixelConfig = SuperpixelConfig()
    refine: RefineConfig = RefineConfig()
    avoid: AvoidConfig = AvoidConfig()
    corridor: CorridorConfig = CorridorConfig()
    health: HealthConfig = HealthConfig()
    mavlink: MavlinkConfig = MavlinkConfig()


def load_config(path: Path | str | None = None) -> StackConfig:
    """Read a stack config YAML (default: fixtures/avoidance/default.yaml).

    Relative ``calibration`` and ``mono.weights`` paths are resolved against the YAML file's
    folder (so a config names its files the same way whatever the working directory), and a
    ``mono.weights`` file that is not there is an error that names it.
    """
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    cfg = validate_model(StackConfig, read_yaml(p, ConfigError), str(p), ConfigError)
    if cfg.calibration is not None and not cfg.calibration.is_absolute():
        cfg = cfg.model_copy(update={"calibration": (p.parent / cfg.calibration).resolve()})
    w = cfg.mono.weights
    if w is not None:
        if not w.is_absolute():
            w = (p.parent / w).resolve()
            cfg = cfg.model_copy(update={"mono": cfg.mono.model_copy(update={"weights": w})})
        if not w.is_file():
            raise ConfigError(f"{p}: mono.weights {w}: no such file (relative paths are read from the YAML's folder)")
    return cfg
