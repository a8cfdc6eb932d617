"""Properties of the corridor law (avoidance/corridor.py) and of the refinement filter
across runs of skipped updates.

The scene is a set of trunks (circles) in the body frame, sampled as the points a depth
camera sees on their near surfaces; the goal is straight ahead unless a test says else.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from avoidance.config import AvoidConfig, CorridorConfig, RefineConfig, load_config
from avoidance.corridor import CorridorPlanner, free_distance, points_from_depth
from avoidance.refine import ScaleOffsetFilter

FAST = settings(max_examples=60, deadline=None)
SHIPPED = load_config()
CC: CorridorConfig = SHIPPED.corridor
AV: AvoidConfig = SHIPPED.avoid
VIEW_HALF = math.radians(56.0)  # the sim rig: 112 deg in all


def trunk_points(fwd_m: float, right_m: float, radius_m: float, n: int = 24) -> np.ndarray:
    """Points on the half of a trunk's surface that faces the vehicle (forward, right)."""
    c = np.array([fwd_m, right_m])
    toward = -c / max(float(np.linalg.norm(c)), 1e-9)
    base = math.atan2(toward[1], toward[0])
    a = base + np.linspace(-math.pi / 2, math.pi / 2, n)
    return np.stack([fwd_m + radius_m * np.cos(a), right_m + radius_m * np.sin(a)], axis=1)


def planner() -> CorridorPlanner:
    return CorridorPlanner(CC, AV, VIEW_HALF)


def fly_one(points: np.ndarray, goal_ne: tuple[float, float] = (20.0, 0.0), yaw: float = 0.0):
    """One step at the origin, heading north (NED), with the given body-frame points."""
    return planner().step(points, (0.0, 0.0), yaw, goal_ne, 1_000_000_000)


@FAST
@given(
    st.floats(0.6, 8.0), st.floats(0.3, 0.95), st.floats(-40.0, 40.0), st.floats(0.1, 0.4)
)
def test_p_coll_never_decreases_when_an_obstacle_comes_nearer(range_m: float, k: float, bearing_deg: float,
                                                             radius_m: float) -> None:
    b = math.radians(bearing_deg)
    far = trunk_points(range_m * math.cos(b), range_m * math.sin(b), radius_m)
    near_r = max(radius_m + 0.05, k * range_m)
    near = trunk_points(near_r * math.cos(b), near_r * math.sin(b), radius_m)
    assert fly_one(near).p_coll >= fly_one(far).p_coll - 1e-12


@FAST
@given(st.floats(0.8, 3.5), st.floats(0.05, 0.35), st.floats(-0.1, 0.1))
@example(d=1.0, radius=0.05, lateral=0.0)  # a 10 cm pole 1 m ahead (p_coll 0.04 under the paper's law)
@example(d=1.0, radius=0.15, lateral=0.0)  # a 30 cm trunk 1 m ahead (v_d 1.4 m/s under the paper's law)
@example(d=3.5, radius=0.0625, lateral=0.09375)  # found by hypothesis: the -10 deg candidate reads 9.99999999999999 deg
def test_an_obstacle_inside_d_c_straight_ahead_brakes_or_steers(d: float, radius: float, lateral: float) -> None:
    """A trunk whose surface is nearer than d_c straight ahead: the command either steers
    the course at least 10 deg away or flies at most half of V_max."""
    cmd = fly_one(trunk_points(d + radius, lateral, radius))
    steer_deg = abs(math.degrees(cmd.chosen_rad))
    assert steer_deg >= 10.0 - 1e-9 or cmd.speed_mps <= 0.5 * AV.v_max_mps  # a 10 deg candidate is 10 deg
    # and what it flies is free of the trunk: the commanded course has room to stop
    if cmd.speed_mps > 0:
        assert cmd.free_m >= cmd.speed_mps * (CC.reaction_s + CC.brake_tau_s) + CC.stop_margin_m - 1e-9


@FAST
@given(
    st.lists(st.tuples(st.floats(0.8, 9.0), st.floats(-5.0, 5.0), st.floats(0.1, 0.4)), min_size=0, max_size=8),
    st.floats(-30.0, 30.0),
)
def test_mirrored_scene_gives_mirrored_command(trunks: list[tuple[float, float, float]], goal_deg: float) -> None:
    pts = [trunk_points(f, r, rad) for f, r, rad in trunks]
    p = np.concatenate(pts) if pts else np.zeros((0, 2))
    g = math.radians(goal_deg)
    goal = (20.0 * math.cos(g), 20.0 * math.sin(g))
    a = fly_one(p, goal)
    mp = p * np.array([1.0, -1.0])
    b = fly_one(mp, (goal[0], -goal[1]))
    # exact ties (a symmetric scene) are broken to the right on purpose: skip them
    assume(not (abs(a.chosen_rad + b.chosen_rad) > 1e-6 and abs(abs(a.chosen_rad) - abs(b.chosen_rad)) < 1e-6))
    assert b.chosen_rad == pytest.approx(-a.chosen_rad, abs=1e-9)
    assert b.course_rad == pytest.approx(-a.course_rad, abs=1e-9)
    assert b.speed_mps == pytest.approx(a.speed_mps, abs=1e-9)
    assert b.p_coll == pytest.approx(a.p_coll, abs=1e-12)


def test_a_trunk_dead_ahead_is_passed_on_a_side() -> None:
    """The paper's law gives δ_t < 1 deg here (its two cameras' terms cancel)."""
    cmd = fly_one(trunk_points(2.0, 0.0, 0.25))
    assert abs(math.degrees(cmd.chosen_rad)) >= 10.0
    # the chosen side's corridor is free well past the trunk
    assert free_distance(trunk_points(2.0, 0.0, 0.25), np.array([cmd.chosen_rad]), CC.radius_m, CC.block_k, 8.0)[0] >= 3.0


def test_blocked_vehicle_stops_and_turns_toward_the_freer_side() -> None:
    # a wall 0.9 m ahead across the whole view, open to the right beyond it
    ys = np.linspace(-4.0, 4.0, 200)
    wall = np.stack([np.full_like(ys, 0.9), ys], axis=1)
    wall = wall[wall[:, 1] < 2.0]  # the right end is open
    pl = planner()
    cmd = pl.step(wall, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
    assert cmd.blocked and cmd.speed_mps == 0.0
    assert cmd.course_rad > 0.0  # turns right, toward the open end
    # and keeps turning the same way while still blocked
    cmd2 = pl.step(wall, (0.0, 0.0), 0.0, (20.0, 0.0), 1_100_000_000)
    assert cmd2.blocked and cmd2.course_rad > 0.0


def test_a_remembered_trunk_beside_the_vehicle_blocks_a_turn_into_it() -> None:
    pl = planner()
    # first frame: a trunk ahead-right at 2 m, 45 deg (in view)
    tr = trunk_points(1.4, 1.4, 0.25)
    pl.step(tr, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
    # the vehicle flew on 1.3 m; the trunk is now 85 deg right, outside the view: not seen
    cmd = pl.step(np.zeros((0, 2)), (1.3, 0.0), 0.0, (1.3, 20.0), 1_200_000_000)
    # the goal is due right, but the remembered trunk blocks the corridor there
    assert abs(math.degrees(cmd.chosen_rad) - 90.0) > 5.0


def test_refined_depth_at_or_below_zero_is_near_not_far() -> None:
    from avoidance.calibration import RigCalibration, pixel_rays
    from avoidance.corridor import CameraRays

    calib = RigCalibration.symmetric(160, 120, 82.0, 15.0, 0.10)
    cam = calib.camera(0)
    rays = pixel_rays(cam, 160, 120) @ cam.R_body_camera.T
    cr = CameraRays(rays, np.asarray(cam.t_body_camera), 1)
    depth = np.full((120, 160), 30.0, dtype=np.float32)
    depth[:, 70:80] = -0.5  # the fit maps these pixels below zero
    pts = points_from_depth(depth, cr, 1.5, CC)
    assert len(pts) > 0 and float(np.min(np.hypot(pts[:, 0], pts[:, 1]))) < 0.3


@FAST
@given(st.integers(0, 2**31), st.integers(1, 40), st.floats(0.5, 3.0), st.floats(-1.0, 1.0))
def test_filter_stays_bounded_across_runs_of_skipped_updates(seed: int, skips: int, s: float, t: float) -> None:
    """After any run of skipped frames, one accepted frame moves (s, t) by at most one
    frame's filter share toward the new fit, and never outside the configured bounds."""
    cfg = RefineConfig(min_points=8, time_constant_s=1.0)
    rng = np.random.default_rng(seed)
    f = ScaleOffsetFilter(cfg)
    x = rng.uniform(0.5, 3.0, 60)
    assert f.update(x, 1.7 * x + 0.6, 0).updated
    held = (f.scale, f.offset_m)
    ns = 0
    for _ in range(skips):
        ns += 100_000_000
        r = f.update(x[:3], x[:3], ns)  # too few points: skipped, held exactly
        assert not r.updated and (f.scale, f.offset_m) == held
    ns += 100_000_000
    y = s * x + t
    ok = y > 0
    assume(int(ok.sum()) >= 8)
    prev = (f.scale, f.offset_m)
    r = f.update(x[ok], y[ok], ns)
    share = 1.0 - math.exp(-0.1 / cfg.time_constant_s)
    if r.updated:
        assert abs(f.scale - prev[0]) <= share * abs(s - prev[0]) + 1e-9
        assert abs(f.offset_m - prev[1]) <= share * abs(t - prev[1]) + 1e-9
    lo, hi = cfg.scale_bounds
    assert lo <= f.scale <= hi and math.isfinite(f.offset_m)


def test_level_rotation_follows_px4_roll_pitch_signs() -> None:
    from avoidance.corridor import level_rotation

    nose = level_rotation(0.0, math.radians(15.0)) @ np.array([1.0, 0.0, 0.0])  # FLU forward
    assert nose[2] == pytest.approx(math.sin(math.radians(15.0)))  # pitch > 0: nose up
    right_wing = level_rotation(math.radians(15.0), 0.0) @ np.array([0.0, -1.0, 0.0])  # FLU right
    assert right_wing[2] == pytest.approx(-math.sin(math.radians(15.0)))  # roll > 0: right wing down


def test_ground_ahead_of_an_accelerating_pitched_down_vehicle_is_not_an_obstacle() -> None:
    """Accelerating pitches the nose down; judged in the body frame the ground 4-6 m ahead
    rises into the flight band and reads as a wall."""
    from avoidance.calibration import RigCalibration, pixel_rays
    from avoidance.corridor import CameraRays, level_rotation

    calib = RigCalibration.symmetric(160, 120, 82.0, 0.0, 0.10)
    cam = calib.camera(0)
    pitch = math.radians(-15.0)
    rays_body = pixel_rays(cam, 160, 120) @ cam.R_body_camera.T
    level = level_rotation(0.0, pitch)
    rays_level = rays_body @ level.T
    alt = 1.5
    # true z-depth of the flat ground seen through the pitched camera (sky: far)
    with np.errstate(divide="ignore"):
        z = np.where(rays_level[..., 2] < -1e-6, alt / -rays_level[..., 2], 100.0)
    cr = CameraRays(rays_body, np.zeros(3), 1)
    assert len(points_from_depth(z, cr, alt, CC, level)) == 0
    assert len(points_from_depth(z, cr, alt, CC, None)) > 0  # what the attitude-blind rule saw


def test_blocked_next_to_a_trunk_backs_off_from_it() -> None:
    # a trunk 0.45 m ahead-left of the centre (the props are 0.35 m out), everything else walled
    ys = np.linspace(-4.0, 4.0, 200)
    wall = np.stack([np.full_like(ys, 0.7), ys], axis=1)
    near = np.array([[0.3, -0.33], [0.31, -0.32]])
    pl = planner()
    cmd = pl.step(np.concatenate([wall, near]), (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
    assert cmd.blocked and cmd.speed_mps == pytest.approx(CC.retreat_mps)
    away = cmd.velocity_course_rad
    assert math.cos(away - math.atan2(-0.33, 0.3)) < -0.9  # straight away from the trunk


# the shipped config brakes (stop_brake_gain 1.0 since the twenty-first session); the brake's
# tests compare it with the same law without it
BBRAKE = CC.model_copy(update={"stop_brake_gain": 1.0})
NOBRAKE = CC.model_copy(update={"stop_brake_gain": 0.0})
# The shipped config keeps near points at the view's edges (memory_edge_deg); tests of the other
# memory options switch it off, so that what they see is their own option's doing.
NOEDGE = CC.model_copy(update={"memory_edge_deg": 0.0})


def _walled(near: bool) -> np.ndarray:
    """A wall 0.7 m ahead across the view (blocked), and, with ``near``, a trunk face 0.45 m
    ahead-left of the centre (the retreat's trigger)."""
    ys = np.linspace(-4.0, 4.0, 200)
    wall = np.stack([np.full_like(ys, 0.7), ys], axis=1)
    return np.concatenate([wall, np.array([[0.3, -0.33], [0.31, -0.32]])]) if near else wall


@FAST
@given(st.floats(0.0, 3.0), st.floats(-math.pi, math.pi), st.booleans(), st.floats(-math.pi, math.pi))
@example(speed=1.34, heading=-0.3, near=False, yaw=0.0)  # forest_dense 57721 field 34: blocked at 1.34 m/s
def test_stop_brake_opposes_the_velocity_and_stays_within_v_max(speed: float, heading: float, near: bool,
                                                                  yaw: float) -> None:
    """``corridor.stop_brake_gain``: blocked and moving, the velocity command has a component
    against the vehicle's velocity at least the gain times its speed less the retreat's, never
    more than V_max; slower than ``stop_brake_min_mps`` it is the law without the option."""
    c, s = math.cos(yaw), math.sin(yaw)
    body = _walled(near)
    vel = (speed * math.cos(heading), speed * math.sin(heading))
    cmd = CorridorPlanner(BBRAKE, AV, VIEW_HALF).step(body, (0.0, 0.0), yaw, (20.0 * c, 20.0 * s), 1_000_000_000, vel)
    plain = CorridorPlanner(NOBRAKE, AV, VIEW_HALF).step(body, (0.0, 0.0), yaw, (20.0 * c, 20.0 * s), 1_000_000_000, vel)
    assert cmd.blocked and plain.blocked
    assert cmd.speed_mps <= AV.v_max_mps + 1e-9
    if speed < BBRAKE.stop_brake_min_mps:
        assert cmd.speed_mps == pytest.approx(plain.speed_mps)
        assert cmd.velocity_course_rad == pytest.approx(plain.velocity_course_rad)
        return
    m = cmd.velocity_course_rad
    along = cmd.speed_mps * (math.cos(m) * math.cos(heading) + math.sin(m) * math.sin(heading))
    if cmd.speed_mps < AV.v_max_mps - 1e-9:  # not capped: the exact sum
        assert along <= -BBRAKE.stop_brake_gain * speed + plain.speed_mps + 1e-9
    else:
        assert along < 0.0


def test_stop_brake_stops_sooner_than_a_zero_setpoint() -> None:
    """Blocked at 1.3 m/s toward the wall, the command reverses the velocity (1.3 m/s back),
    where the law without the option commands 0."""
    cmd = CorridorPlanner(BBRAKE, AV, VIEW_HALF).step(_walled(False), (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000,
                                                      (1.3, 0.0))
    assert cmd.blocked
    assert cmd.speed_mps == pytest.approx(1.3)
    assert math.cos(cmd.velocity_course_rad) == pytest.approx(-1.0)
    plain = CorridorPlanner(NOBRAKE, AV, VIEW_HALF).step(_walled(False), (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000,
                                                    (1.3, 0.0))
    assert plain.speed_mps == 0.0


@FAST
@given(st.floats(0.5, 2.5), st.floats(-0.6, 0.6), st.floats(0.6, 1.4))
@example(speed=1.34, heading=-0.3, d=0.9)  # i19t, forest_dense 57721 field 34: a trunk the velocity heads for
@example(speed=2.5, heading=0.0, d=1.0)  # found by hypothesis: the brake is capped at V_max (2 m/s)
def test_stop_brake_acts_where_the_law_stops_unblocked_and_never_where_it_flies(speed: float, heading: float,
                                                                               d: float) -> None:
    """Not blocked, a trunk ``d`` m along the vehicle's velocity and a free view elsewhere: where the
    law without the option commands (almost) 0, the option reverses the velocity; where it
    commands a speed to fly, the option changes nothing."""
    pts = trunk_points((d + 0.2) * math.cos(heading), (d + 0.2) * math.sin(heading), 0.2)
    vel = (speed * math.cos(heading), speed * math.sin(heading))
    args = (pts, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000, vel)
    plain = CorridorPlanner(NOBRAKE, AV, VIEW_HALF).step(*args)
    cmd = CorridorPlanner(BBRAKE, AV, VIEW_HALF).step(*args)
    assume(not plain.blocked)
    if plain.speed_mps >= BBRAKE.stop_brake_below_mps:
        assert cmd.speed_mps == pytest.approx(plain.speed_mps)
        assert cmd.velocity_course_rad == pytest.approx(plain.velocity_course_rad)
    else:
        m = cmd.velocity_course_rad
        along = cmd.speed_mps * (math.cos(m) * math.cos(heading) + math.sin(m) * math.sin(heading))
        assert cmd.speed_mps <= AV.v_max_mps + 1e-9
        if cmd.speed_mps < AV.v_max_mps - 1e-9:  # not capped: the exact sum
            assert along <= -BBRAKE.stop_brake_gain * speed + plain.speed_mps + 1e-9
        else:
            assert along < 0.0


def test_ground_pushed_below_zero_by_the_offset_is_still_the_ground() -> None:
    """With t < 0 the smallest mono depths, the ground under the vehicle, refine to <= 0
    first; those pixels must not become obstacles 0.1 m ahead (an open field read as blocked)."""
    from avoidance.calibration import RigCalibration, pixel_rays
    from avoidance.corridor import CameraRays

    calib = RigCalibration.symmetric(160, 120, 82.0, 15.0, 0.10)
    cam = calib.camera(0)
    rays = pixel_rays(cam, 160, 120) @ cam.R_body_camera.T
    cr = CameraRays(rays, np.asarray(cam.t_body_camera), 1)
    depth = np.full((120, 160), 40.0, dtype=np.float32)
    depth[90:, :] = -0.2  # the lower image: ground, refined below zero
    assert len(points_from_depth(depth, cr, 1.5, CC)) == 0


BRAKE = NOBRAKE.model_copy(update={"brake_from_actual": True})  # its "0" is the stop brake's trigger


def _speed_at(cc: CorridorConfig, pts: np.ndarray, speed_mps: float) -> float:
    """The commanded speed one step sees with the vehicle flying north at ``speed_mps``."""
    p = CorridorPlanner(cc, AV, VIEW_HALF)
    return p.step(pts, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000, (speed_mps, 0.0)).speed_mps


@FAST
@given(st.floats(1.0, 6.0), st.floats(-0.3, 0.3), st.floats(0.1, 0.4), st.floats(0.0, 3.0), st.floats(0.0, 1.0))
@example(d=2.1, lateral=0.0, radius=0.2, u=2.5, du=0.0)  # forest_dense seed 1 (acceptance): 2.5 m/s, a trunk 2.1 m ahead
def test_brake_from_actual_speed_never_commands_more_when_faster(d: float, lateral: float, radius: float, u: float,
                                                                 du: float) -> None:
    """``corridor.brake_from_actual``: a faster vehicle is never commanded a higher speed, it
    is never commanded more than the law without the option, and below the speed at which
    the law reads the velocity at all, the two laws agree."""
    pts = trunk_points(d + radius, lateral, radius)
    slow, fast = _speed_at(BRAKE, pts, u), _speed_at(BRAKE, pts, u + du)
    assert fast <= slow + 1e-9
    plain = _speed_at(NOBRAKE, pts, u)
    assert slow <= plain + 1e-9
    if u <= 0.3:  # too slow for the velocity check: both laws ignore the actual speed
        assert slow == pytest.approx(plain)


def test_brake_from_actual_speed_commands_zero_when_twice_too_fast() -> None:
    """At twice the speed the free distance allows, the command is 0 (the hardest braking
    PX4's velocity loop gives), not the safe speed the law without the option commands."""
    pts = trunk_points(2.3, 0.0, 0.2)  # surface 2.1 m ahead
    p = CorridorPlanner(CC, AV, VIEW_HALF)
    free = float(free_distance(pts, np.array([0.0]), CC.min_radius_m, CC.block_k, CC.lookahead_m)[0])
    safe = p.safe_speed(free)
    assert 0.5 < safe < 2.0
    assert _speed_at(BRAKE, pts, 2.0 * safe + 0.1) == 0.0
    assert _speed_at(NOBRAKE, pts, 2.0 * safe + 0.1) > 0.5


def _free_distance_all_points(points_fr: np.ndarray, headings: np.ndarray, radius_m: float, block_k: int,
                              cap_m: float) -> np.ndarray:
    """free_distance as it was before far points were dropped first: every point counts."""
    th = np.asarray(headings, dtype=np.float64).reshape(1, -1)
    if points_fr.size == 0:
        return np.full(th.shape[1], cap_m)
    x, y = points_fr[:, :1], points_fr[:, 1:2]
    c, s = np.cos(th), np.sin(th)
    along, lat = x * c + y * s, -x * s + y * c
    hit = (along > 0.0) & (np.abs(lat) < radius_m)
    d = np.where(hit, along - np.sqrt(np.maximum(0.0, radius_m * radius_m - lat * lat)), np.inf)
    k = min(block_k, d.shape[0])
    return np.clip(np.partition(d, k - 1, axis=0)[k - 1], 0.0, cap_m)


@FAST
@given(
    pts=st.lists(st.tuples(st.floats(-25.0, 25.0), st.floats(-25.0, 25.0)), min_size=0, max_size=40),
    radius=st.floats(0.05, 1.5),
    block_k=st.integers(1, 4),
    cap=st.floats(0.5, 12.0),
    ring=st.floats(0.0, 1.0),
)
@example(pts=[(9.6, 0.0), (9.6000001, 0.0), (9.59, 0.0)], radius=0.8, block_k=2, cap=8.0, ring=0.0)
@example(pts=[(1.0, 0.0), (30.0, 0.0)], radius=0.55, block_k=2, cap=8.0, ring=0.0)
def test_free_distance_drops_only_points_that_cannot_matter(pts, radius, block_k, cap, ring):
    """Dropping the points farther than cap + 2r changes nothing, bit for bit, also with points
    placed right at that distance (``ring`` puts some of them there)."""
    arr = np.array(pts, dtype=np.float64).reshape(-1, 2)
    if len(arr) and ring > 0.5:
        a = np.linspace(-math.pi, math.pi, len(arr), endpoint=False)
        r = cap + 2.0 * radius + (ring - 0.75) * 1e-6
        arr = np.concatenate([arr, np.stack([r * np.cos(a), r * np.sin(a)], axis=1)])
    headings = np.linspace(-1.2, 1.2, 25)
    got = free_distance(arr, headings, radius, block_k, cap)
    want = _free_distance_all_points(arr, headings, radius, block_k, cap)
    assert np.array_equal(got, want)


@FAST
@given(st.floats(0.5, 1.4), st.floats(3.0, 14.0), st.sampled_from([-1.0, 1.0]), st.floats(1.4, 2.5))
def test_a_near_point_at_the_view_edge_outlives_a_far_reading_there(
    range_m: float, edge_off_deg: float, side: float, far_k: float
) -> None:
    """``memory_edge_deg``: a trunk remembered near the vehicle, now in the outer band of the
    view where the frame reads it ``far_k`` times too far, is still remembered (kept until
    memory_s); with the option off, or in the middle of the view, the frame's reading wins."""
    b = side * (VIEW_HALF - math.radians(edge_off_deg))
    seen = np.array([[range_m * math.cos(b), range_m * math.sin(b)]] * 3)
    far = seen * far_k

    def remembered_after(cfg: CorridorConfig, pts0: np.ndarray, pts1: np.ndarray) -> np.ndarray:
        pl = CorridorPlanner(cfg, AV, VIEW_HALF)
        pl.step(pts0, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
        pl.step(pts1, (0.0, 0.0), 0.0, (20.0, 0.0), 1_100_000_000)
        old = pl._mem_t == 1_000_000_000
        return pl._mem_ne[old]

    on = CC.model_copy(update={"memory_edge_deg": 15.0, "memory_edge_range_m": 1.5})
    off = CC.model_copy(update={"memory_edge_deg": 0.0})
    kept = remembered_after(on, seen, far)
    assert len(kept) == 3 and np.allclose(kept, seen)  # NED = body at the origin, heading north
    assert len(remembered_after(off, seen, far)) == 0
    # in the middle of the view the frame is authoritative, with the option on too
    mid = np.array([[range_m, 0.0]] * 3)
    assert len(remembered_after(on, mid, mid * far_k)) == 0
    # and a point beyond memory_edge_range_m at the edge is not kept
    beyond = seen * (1.6 / range_m)
    assert len(remembered_after(on, beyond, beyond * far_k)) == 0


@FAST
@given(st.floats(0.6, 1.4), st.floats(-20.0, 20.0), st.floats(1.5, 3.0))
def test_a_near_stereo_point_outlives_a_frame_that_no_longer_sees_it(
    range_m: float, bearing_deg: float, far_k: float
) -> None:
    """``memory_stereo_range_m``: a beam stereo measured 0.6-1.4 m ahead, which the next frame
    reads far (below the stereo cut only the network sees it), is still remembered; a mono
    point there is not, nor is a stereo point beyond the range, nor with the option off."""
    b = math.radians(bearing_deg)
    seen = np.array([[range_m * math.cos(b), range_m * math.sin(b)]] * 3)

    def remembered_after(cfg: CorridorConfig, pts0: np.ndarray, stereo: bool) -> np.ndarray:
        pl = CorridorPlanner(cfg, AV, VIEW_HALF)
        pl.step(pts0, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000, stereo_mask=np.full(len(pts0), stereo))
        pl.step(pts0 * far_k, (0.0, 0.0), 0.0, (20.0, 0.0), 1_100_000_000)
        return pl._mem_ne[pl._mem_t == 1_000_000_000]

    on = NOEDGE.model_copy(update={"memory_stereo_range_m": 1.5})
    kept = remembered_after(on, seen, True)
    assert len(kept) == 3 and np.allclose(kept, seen)
    assert len(remembered_after(on, seen, False)) == 0
    assert len(remembered_after(NOEDGE.model_copy(update={"memory_stereo_range_m": 0.0}), seen, True)) == 0
    assert len(remembered_after(on, seen * (1.6 / range_m), True)) == 0
    # and a kept point blocks the corridor ahead that the far reading left open
    pl = CorridorPlanner(on, AV, VIEW_HALF)
    ahead = np.array([[range_m, 0.0]] * 3)
    pl.step(ahead, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000, stereo_mask=np.ones(3, dtype=bool))
    cmd = pl.step(ahead * far_k, (0.0, 0.0), 0.0, (20.0, 0.0), 1_100_000_000)
    assert cmd.p_coll == fly_one(ahead).p_coll


@FAST
@given(st.floats(0.3, 2.4), st.floats(60.0, 120.0), st.sampled_from([-1.0, 1.0]), st.floats(1.6, 5.9))
@example(range_m=1.2, bearing_deg=76.0, side=1.0, age_s=3.0)  # narrow_passage 69314 field 5: a wall end 3 s out of view
@example(range_m=1.4999, bearing_deg=100.0, side=-1.0, age_s=2.0)  # found by hypothesis: 1.5 m itself is rounding's to
@example(range_m=1.5001, bearing_deg=100.0, side=-1.0, age_s=2.0)  # decide, so the property holds either side of it
def test_a_point_beside_the_vehicle_is_kept_past_memory_s_while_it_stays_near(
    range_m: float, bearing_deg: float, side: float, age_s: float
) -> None:
    """``memory_keep_near_m``: a point seen once, then on the blind side ``range_m`` from the
    vehicle for ``age_s`` (longer than memory_s, shorter than memory_keep_near_s) is still
    remembered while nearer than memory_keep_near_m, and forgotten beyond it, after
    memory_keep_near_s, or with the option off (then after memory_s, as before)."""
    assume(abs(range_m - 1.5) > 1e-6)  # at the bound itself hypot's rounding decides
    b = side * math.radians(bearing_deg)  # out of the view (half-width VIEW_HALF, < 60 deg)
    p = np.array([[range_m * math.cos(b), range_m * math.sin(b)]] * 3)
    none = np.zeros((0, 2))

    def kept(cfg: CorridorConfig, age: float) -> int:
        pl = CorridorPlanner(cfg, AV, VIEW_HALF)
        pl.step(p, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
        t = 1_000_000_000
        while t < 1_000_000_000 + int(age * 1e9):  # empty frames at 10 Hz, the vehicle still
            t += 100_000_000
            pl.step(none, (0.0, 0.0), 0.0, (20.0, 0.0), t)
        return int((pl._mem_t == 1_000_000_000).sum())

    on = CC.model_copy(update={"memory_keep_near_m": 1.5, "memory_keep_near_s": 6.0})
    assert kept(on, age_s) == (3 if range_m < 1.5 else 0)
    assert kept(CC.model_copy(update={"memory_keep_near_m": 0.0}), age_s) == 0
    assert kept(on, 6.3) == 0


def test_a_walker_ahead_caps_the_speed_and_one_behind_does_not() -> None:
    """``moving_slow_mps``: a moving point within ``moving_slow_range_m`` ahead caps the speed;
    one behind the vehicle, or the option off, leaves the open-field speed."""
    cfg = CC.model_copy(update={"predict_s": 2.5, "moving_slow_mps": 1.0, "moving_slow_range_m": 6.0})
    walker = (np.array([[4.0, 3.0]]), np.array([[0.0, -1.2]]))  # ahead-right, walking left
    behind = (np.array([[-3.0, 2.0]]), np.array([[0.0, -1.2]]))
    empty = np.zeros((0, 2))

    def speed(c: CorridorConfig, moving: tuple[np.ndarray, np.ndarray]) -> float:
        return CorridorPlanner(c, AV, VIEW_HALF).step(empty, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000,
                                                       moving_fr=moving).speed_mps

    assert speed(cfg, walker) == pytest.approx(1.0)
    assert speed(cfg, behind) == pytest.approx(AV.v_max_mps)
    assert speed(cfg.model_copy(update={"moving_slow_mps": 0.0}), behind) == pytest.approx(AV.v_max_mps)
    assert speed(cfg.model_copy(update={"moving_slow_mps": 0.0}), walker) > 1.0


@FAST
@given(st.floats(0.5, 1.1), st.floats(-40.0, 40.0), st.integers(3, 8))
@example(range_m=1.0, bearing_deg=34.0, n_frames=3)  # found by hypothesis once memory_edge_deg shipped: the flicker's point lay in the edge band
def test_a_near_surface_seen_again_and_again_does_not_vanish_when_the_frame_loses_it(
    range_m: float, bearing_deg: float, n_frames: int
) -> None:
    """``memory_sticky_m``: a beam seen where it stands in ``n_frames`` frames, then missing from
    the frame (the network reads it as the ground), still blocks the corridor it lies in; a
    point seen in one frame only (a flicker) is forgotten, and so is everything with the
    option off."""
    b = math.radians(bearing_deg)
    beam = np.array([[range_m * math.cos(b), range_m * math.sin(b) + dy] for dy in (-0.05, 0.0, 0.05)])
    on = NOEDGE.model_copy(update={"memory_sticky_m": 1.2, "memory_sticky_frames": 3})
    empty = np.zeros((0, 2))

    def after(cfg: CorridorConfig, frames: int) -> CorridorPlanner:
        pl = CorridorPlanner(cfg, AV, VIEW_HALF)
        t = 1_000_000_000
        for _ in range(frames):
            pl.step(beam, (0.0, 0.0), 0.0, (20.0, 0.0), t)
            t += 100_000_000
        pl.step(empty, (0.0, 0.0), 0.0, (20.0, 0.0), t)
        return pl

    kept = after(on, n_frames)
    assert len(kept._mem_ne) >= 3 and np.min(np.hypot(kept._mem_ne[:, 0], kept._mem_ne[:, 1])) < range_m + 0.06
    assert len(after(on, 1)._mem_ne) == 0
    assert len(after(NOEDGE.model_copy(update={"memory_sticky_m": 0.0}), n_frames)._mem_ne) == 0
    # the kept surface blocks as the seen one did
    t_next = 1_000_000_000 + (n_frames + 1) * 100_000_000
    cmd = kept.step(empty, (0.0, 0.0), 0.0, (20.0, 0.0), t_next)
    seen = CorridorPlanner(on, AV, VIEW_HALF).step(beam, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
    assert cmd.p_coll >= seen.p_coll


REPEL = {"repel_range_m": 0.9, "repel_mps": 0.3}


@FAST
@given(st.floats(0.45, 0.85), st.floats(40.0, 120.0), st.floats(0.02, 0.3), st.booleans())
def test_a_surface_beside_pushes_the_vehicle_away_and_a_nearer_one_harder(
    range_m: float, bearing_deg: float, closer_m: float, left: bool
) -> None:
    """``repel_range_m``: a trunk face beside the vehicle (40-120° off the nose), nearer than the
    range, adds to the course's velocity a push away from it (the yaw and the course's speed are
    those of the option off); the same face nearer pushes no less; the mirrored face gives the
    mirrored push; beyond the range there is none."""
    cfg = CC.model_copy(update=REPEL)
    sgn = -1.0 if left else 1.0

    def face(rng: float, s: float = 1.0) -> np.ndarray:
        # a short arc of points on the face, all at rng from the vehicle
        ang = math.radians(s * sgn * bearing_deg) + np.radians(np.linspace(-3.0, 3.0, 5))
        return np.stack([rng * np.cos(ang), rng * np.sin(ang)], axis=1)

    def velocity(pts: np.ndarray, c: CorridorConfig) -> tuple[np.ndarray, float, bool]:
        k = CorridorPlanner(c, AV, VIEW_HALF).step(pts, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
        th = k.velocity_course_rad
        return k.speed_mps * np.array([math.cos(th), math.sin(th)]), k.course_rad, k.blocked

    def push(pts: np.ndarray) -> np.ndarray | None:
        on, course_on, blocked = velocity(pts, cfg)
        off, course_off, _ = velocity(pts, CC)
        if blocked:
            return None
        assert course_on == course_off
        return on - off  # (north = forward, east = right)

    p1, p2 = push(face(range_m)), push(face(max(0.4, range_m - closer_m)))
    if p1 is None or p2 is None:
        return
    away = -np.array([math.cos(math.radians(sgn * bearing_deg)), math.sin(math.radians(sgn * bearing_deg))])
    assert float(p1 @ away) > 0.0
    assert float(np.hypot(*p2)) >= float(np.hypot(*p1)) - 1e-9
    m = push(face(range_m, -1.0))
    if m is not None:
        assert m == pytest.approx(p1 * np.array([1.0, -1.0]), abs=1e-9)
    far = push(face(0.95))
    assert far is None or float(np.hypot(*far)) == pytest.approx(0.0, abs=1e-12)


def test_the_push_is_repel_mps_at_the_vehicles_radius() -> None:
    """The push's size: repel_mps with the nearest points at the vehicle's 0.35 m radius, half of
    it halfway to repel_range_m, none from a single stray point (block_k = 2)."""
    pl = CorridorPlanner(CC.model_copy(update=REPEL), AV, VIEW_HALF)
    beside = np.array([[0.0, 0.35], [0.0, 0.35]])
    motion, v = pl._repel(beside, 0.0, 0.0, 0.0)
    assert v == pytest.approx(0.3) and motion == pytest.approx(-math.pi / 2)  # pushed left (west)
    motion, v = pl._repel(np.array([[0.0, 0.625], [0.0, 0.625]]), 0.0, 0.0, 0.0)
    assert v == pytest.approx(0.15)
    assert pl._repel(np.array([[0.0, 0.35]]), 0.0, 0.0, 1.0) == (None, 1.0)


LOOK = {"motion_view_deg": 20.0}


def _course_ahead_of_nose(pts: np.ndarray, c: CorridorConfig, ahead_deg: float, goal_deg: float):
    """One step with the previous course ``ahead_deg`` right of the nose (the autopilot turns the
    nose at 45 deg/s while the course may turn at 90): the goal at ``goal_deg`` (body frame)."""
    pl = CorridorPlanner(c, AV, VIEW_HALF)
    pl.course_prev = math.radians(ahead_deg)
    pl.chosen_prev = math.radians(ahead_deg)
    g = math.radians(goal_deg)
    return pl.step(pts, (0.0, 0.0), 0.0, (20.0 * math.cos(g), 20.0 * math.sin(g)), 1_000_000_000)


@FAST
@given(
    st.lists(st.tuples(st.floats(0.8, 9.0), st.floats(-5.0, 5.0), st.floats(0.1, 0.4)), min_size=0, max_size=8),
    st.floats(-50.0, 50.0), st.floats(-60.0, 60.0), st.floats(5.0, 40.0),
)
@example(trunks=[], ahead_deg=40.0, goal_deg=60.0, view_deg=20.0)  # a free field, the course 40 deg ahead
@example(trunks=[(1.0, 1.0, 0.25), (1.0, -0.625, 0.25)], ahead_deg=0.0, goal_deg=0.0, view_deg=5.0)  # found by hypothesis: the squeeze
def test_the_velocity_stays_within_motion_view_deg_of_the_nose(
    trunks: list[tuple[float, float, float]], ahead_deg: float, goal_deg: float, view_deg: float
) -> None:
    """``motion_view_deg``: whatever the scene and however far the course has run ahead of the
    nose, the velocity points within that angle of the nose, the yaw setpoint (the course) is the
    option-off one, and the speed is one the vehicle can stop from along the velocity's direction."""
    pts = [trunk_points(f, r, rad) for f, r, rad in trunks]
    p = np.concatenate(pts) if pts else np.zeros((0, 2))
    on = _course_ahead_of_nose(p, CC.model_copy(update={"motion_view_deg": view_deg}), ahead_deg, goal_deg)
    off = _course_ahead_of_nose(p, CC, ahead_deg, goal_deg)
    assert on.course_rad == off.course_rad and on.chosen_rad == off.chosen_rad and on.blocked == off.blocked
    if on.blocked:
        return
    assert abs(math.degrees(on.velocity_course_rad)) <= view_deg + 1e-9
    if abs(math.degrees(off.course_rad)) <= view_deg:
        assert on.velocity_course_rad == off.velocity_course_rad and on.speed_mps == off.speed_mps
    if on.speed_mps > 0:
        # at the narrowest corridor the law flies (min_radius_m: the squeeze when no normal one is free)
        free_move = float(free_distance(p, np.array([on.velocity_course_rad]), CC.min_radius_m, CC.block_k,
                                        CC.lookahead_m)[0]) if len(p) else CC.lookahead_m
        assert on.speed_mps * (CC.reaction_s + CC.brake_tau_s) + CC.stop_margin_m <= free_move + 1e-9


def test_a_surface_on_the_turning_side_slows_a_velocity_kept_near_the_nose() -> None:
    """The course (and the goal) 45 deg right of the nose and free; a trunk 1.4 m ahead, 10 deg
    right: with the option off the vehicle flies the free course at full speed; with it on it flies
    the 20 deg direction, whose corridor the trunk blocks, so it slows to what stopping there allows."""
    tr = trunk_points(1.4 * math.cos(math.radians(10.0)), 1.4 * math.sin(math.radians(10.0)), 0.2)
    off = _course_ahead_of_nose(tr, CC, 45.0, 45.0)
    on = _course_ahead_of_nose(tr, CC.model_copy(update=LOOK), 45.0, 45.0)
    assert off.speed_mps == pytest.approx(AV.v_max_mps)
    assert math.degrees(on.velocity_course_rad) == pytest.approx(20.0)
    assert on.speed_mps < 0.5 * off.speed_mps


@FAST
@given(
    st.lists(st.tuples(st.floats(0.8, 9.0), st.floats(-5.0, 5.0), st.floats(0.1, 0.4)), min_size=0, max_size=8),
    st.floats(-50.0, 50.0), st.floats(-60.0, 60.0),
)
def test_motion_view_mirrored_scene_gives_mirrored_velocity(
    trunks: list[tuple[float, float, float]], ahead_deg: float, goal_deg: float
) -> None:
    pts = [trunk_points(f, r, rad) for f, r, rad in trunks]
    p = np.concatenate(pts) if pts else np.zeros((0, 2))
    c = CC.model_copy(update=LOOK)
    a = _course_ahead_of_nose(p, c, ahead_deg, goal_deg)
    b = _course_ahead_of_nose(p * np.array([1.0, -1.0]), c, -ahead_deg, -goal_deg)
    assume(not (abs(a.chosen_rad + b.chosen_rad) > 1e-6 and abs(abs(a.chosen_rad) - abs(b.chosen_rad)) < 1e-6))
    assert b.velocity_course_rad == pytest.approx(-a.velocity_course_rad, abs=1e-9)
    assert b.speed_mps == pytest.approx(a.speed_mps, abs=1e-9)


TURN = {"turn_slow_deg": 15.0, "turn_stop_deg": 45.0}


def _turning(pts: np.ndarray, c: CorridorConfig, ahead_deg: float, goal_deg: float, vel_deg: float, speed: float):
    """One step with the previous course ``ahead_deg`` right of the nose and the vehicle's actual
    velocity ``speed`` m/s at ``vel_deg`` (body frame); the goal at ``goal_deg``."""
    pl = CorridorPlanner(c, AV, VIEW_HALF)
    pl.course_prev = pl.chosen_prev = math.radians(ahead_deg)
    g, w = math.radians(goal_deg), math.radians(vel_deg)
    return pl.step(pts, (0.0, 0.0), 0.0, (20.0 * math.cos(g), 20.0 * math.sin(g)), 1_000_000_000,
                   velocity_ne_mps=(speed * math.cos(w), speed * math.sin(w)))


@FAST
@given(
    st.lists(st.tuples(st.floats(0.8, 9.0), st.floats(-5.0, 5.0), st.floats(0.1, 0.4)), min_size=0, max_size=8),
    st.floats(-60.0, 60.0), st.floats(-60.0, 60.0), st.floats(-90.0, 90.0), st.floats(0.0, 2.5),
)
@example(trunks=[], ahead_deg=50.0, goal_deg=60.0, vel_deg=0.0, speed=1.0)  # free field, the course 50 deg ahead
@example(trunks=[], ahead_deg=0.0, goal_deg=0.0, vel_deg=-50.0, speed=1.5)  # sliding sideways, course ahead
def test_turn_slow_only_slows_and_stops_a_velocity_far_from_the_nose(
    trunks: list[tuple[float, float, float]], ahead_deg: float, goal_deg: float, vel_deg: float, speed: float
) -> None:
    """``turn_slow_deg``: the yaw setpoint, the choice, the blocked state and the velocity's
    direction are the option-off ones; the speed is never above the option-off speed; it is the
    option-off speed while the commanded and the actual velocity (above 0.3 m/s) point within
    turn_slow_deg of the nose, and 0 once either points turn_stop_deg or more from it."""
    pts = [trunk_points(f, r, rad) for f, r, rad in trunks]
    p = np.concatenate(pts) if pts else np.zeros((0, 2))
    on = _turning(p, NOBRAKE.model_copy(update=TURN), ahead_deg, goal_deg, vel_deg, speed)
    off = _turning(p, NOBRAKE, ahead_deg, goal_deg, vel_deg, speed)
    assert (on.course_rad, on.chosen_rad, on.blocked) == (off.course_rad, off.chosen_rad, off.blocked)
    if on.blocked:
        assert (on.speed_mps, on.velocity_course_rad) == (off.speed_mps, off.velocity_course_rad)
        return
    assert on.velocity_course_rad == off.velocity_course_rad
    assert on.speed_mps <= off.speed_mps + 1e-12
    off_nose = abs(math.degrees(off.velocity_course_rad))
    if speed > 0.3:
        off_nose = max(off_nose, abs(vel_deg))
    if off_nose <= TURN["turn_slow_deg"]:
        assert on.speed_mps == pytest.approx(off.speed_mps, abs=1e-12)
    if off_nose >= TURN["turn_stop_deg"]:
        assert on.speed_mps == 0.0


def test_turn_slow_halves_the_speed_halfway_and_mirrors() -> None:
    """A free field with the goal and the previous course 30 deg right of the nose (halfway from
    15 to 45 deg): half the option-off speed; the mirrored case gives the same speed, mirrored."""
    c = CC.model_copy(update=TURN)
    none = np.zeros((0, 2))
    off = _turning(none, CC, 30.0, 30.0, 0.0, 0.0)
    on = _turning(none, c, 30.0, 30.0, 0.0, 0.0)
    assert math.degrees(on.velocity_course_rad) == pytest.approx(30.0)
    assert on.speed_mps == pytest.approx(0.5 * off.speed_mps) and off.speed_mps > 1.0
    mirror = _turning(none, c, -30.0, -30.0, 0.0, 0.0)
    assert mirror.speed_mps == pytest.approx(on.speed_mps)
    assert mirror.velocity_course_rad == pytest.approx(-on.velocity_course_rad)


def test_turn_stop_must_lie_beyond_turn_slow() -> None:
    with pytest.raises(ValueError, match="turn_stop_deg"):
        CorridorConfig(turn_slow_deg=40.0, turn_stop_deg=30.0)
    assert CorridorConfig(turn_slow_deg=0.0, turn_stop_deg=10.0).turn_slow_deg == 0.0
