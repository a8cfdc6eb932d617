"""Moving-obstacle tracking of the corridor law (avoidance/tracks.py): static obstacles stay
static whatever the vehicle does and however wrong the range scale is; an obstacle that
walks across the path is found, with its velocity, and predicted ahead of itself. Both
trackers (``track_filter: slope`` and ``gather``) are held to the same properties; the
gathering one also keeps one track on a person whose face the range noise splits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from avoidance.config import CorridorConfig
from avoidance.corridor import free_distance, free_distance_moving
from avoidance.tracks import (
    GatherTracker,
    MotionTracker,
    cross_speed,
    in_wide_segment,
    segments,
    walker_states,
)

CFG = CorridorConfig(predict_s=1.5)
TRACKERS = pytest.mark.parametrize("make", [MotionTracker, GatherTracker], ids=["slope", "gather"])
DT_NS = 100_000_000  # 10 Hz


def _face(centre: np.ndarray, radius: float, eye: np.ndarray, n: int = 41) -> np.ndarray:
    """Points on the half of a circle that faces ``eye`` (what a camera sees of a trunk; about
    as dense as the stack's columns, 0.5° apart, at 1.5 m)."""
    to_eye = math.atan2(eye[1] - centre[1], eye[0] - centre[0])
    a = to_eye + np.linspace(-1.2, 1.2, n)
    return centre + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _seen(objs: list[np.ndarray], eye: np.ndarray, scale: float, radius: float = 0.25) -> np.ndarray:
    """The faces of ``objs`` from ``eye``, with every range ``scale`` times the truth."""
    pts = np.concatenate([_face(c, radius, eye) for c in objs])
    return eye + scale * (pts - eye)


def _separated_trunks(seed: int, n: int = 4, spacing_m: float = 1.5) -> list[np.ndarray]:
    """``n`` trunk centres ahead, at least ``spacing_m`` apart (trunks nearer each other merge
    into one face in the view: see the xfail below)."""
    rng = np.random.default_rng(seed)
    objs: list[np.ndarray] = []
    while len(objs) < n:
        c = np.array([rng.uniform(2.0, 7.0), rng.uniform(-4.0, 4.0)])
        if all(float(np.hypot(*(c - o))) >= spacing_m for o in objs):
            objs.append(c)
    return objs


@TRACKERS
@settings(max_examples=40, deadline=None)
@given(
    speed=st.floats(0.0, 2.0),
    heading=st.floats(-math.pi, math.pi),
    scale=st.floats(0.7, 1.3),
    seed=st.integers(0, 2**31 - 1),
)
def test_static_obstacles_never_count_as_moving(make, speed, heading, scale, seed):
    """A range read ``scale`` times the truth makes a static trunk drift by (scale − 1) times
    the vehicle's velocity: that is not motion."""
    objs = _separated_trunks(seed)
    vel = speed * np.array([math.cos(heading), math.sin(heading)])
    tr = make(CFG)
    for k in range(25):
        eye = vel * k * 0.1
        if min(float(np.hypot(*(c - eye))) for c in objs) < 1.0:
            break  # the vehicle would avoid it (or hit it): not a scene to track through
        pts = _seen(objs, eye, scale)
        tr.update(pts, (float(eye[0]), float(eye[1])), k * DT_NS, (float(vel[0]), float(vel[1])))
        assert tr.moving_tracks() == []
        assert len(tr.moving_points()[0]) == 0
        assert tr.moving_mask.shape == (len(pts),) and not tr.moving_mask.any()


@settings(max_examples=30, deadline=None)
@given(
    walk=st.floats(0.9, 1.6),
    side=st.sampled_from([-1.0, 1.0]),
    vehicle_speed=st.floats(0.0, 1.5),
    scale=st.floats(0.9, 1.1),
)
def test_a_person_crossing_the_path_is_found_and_predicted(walk, side, vehicle_speed, scale):
    tr = MotionTracker(CFG)
    found = None
    trunk = np.array([4.0, -side * 2.0])  # a static trunk on the other side
    for k in range(20):
        t = k * 0.1
        eye = np.array([vehicle_speed * t, 0.0])
        person = np.array([6.0, side * (3.0 - walk * t)])  # walks toward the path (north-east frame)
        pts = _seen([person, trunk], eye, scale)
        tr.update(pts, (float(eye[0]), float(eye[1])), k * DT_NS, (vehicle_speed, 0.0))
        if tr.moving_tracks():
            found = (k, tr.moving_tracks()[0], tr.moving_points())
            # this frame's points of the moving track: the person's (the first face), not the trunk's
            n_face = len(pts) // 2
            assert tr.moving_mask[n_face:].sum() == 0 and tr.moving_mask[:n_face].sum() >= n_face // 2
            break
    assert found is not None, "never tracked as moving"
    k, (_centre, v), (pts, vel) = found
    assert k <= 8  # within 0.8 s at 10 Hz
    assert abs(v[0]) < 0.3 and abs(v[1] + side * walk) < 0.35
    # its points are the person's (as seen, range scale included), each with the track's velocity
    person = np.array([6.0, side * (3.0 - walk * k * 0.1)])
    assert np.all(np.hypot(*(pts - person).T) < 0.35 + abs(1.0 - scale) * 7.0)
    assert np.allclose(vel, v)


def _crossing_scene(k: int, walk: float, side: float, vehicle_speed: float, scale: float,
                    split: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame ``k`` (10 Hz) of a person 6 m ahead walking across the path toward it, and a
    static trunk on the other side: (points, eye, person). With ``split`` the far half of the
    person's face reads 0.4 m farther on every other frame, as the network's range does: the
    face falls into two segments."""
    t = k * 0.1
    eye = np.array([vehicle_speed * t, 0.0])
    person = np.array([6.0, side * (3.0 - walk * t)])
    trunk = np.array([4.0, -side * 2.0])
    face = eye + scale * (_face(person, 0.25, eye) - eye)
    if split and k % 2:
        half = np.arange(len(face)) >= len(face) // 2
        u = (face[half] - eye) / np.hypot(*(face[half] - eye).T)[:, None]
        face[half] += 0.4 * u
    return np.concatenate([face, _seen([trunk], eye, scale)]), eye, person


@settings(max_examples=30, deadline=None)
@given(
    walk=st.floats(0.9, 1.6),
    side=st.sampled_from([-1.0, 1.0]),
    vehicle_speed=st.floats(0.0, 1.5),
    scale=st.floats(0.9, 1.1),
    split=st.booleans(),
)
def test_the_gathering_tracker_follows_one_person_with_its_velocity(walk, side, vehicle_speed, scale, split):
    """``track_filter: gather``: the crossing person is moving within 1.2 s, only the person's
    points are marked, one track stays on it (split face or not), and after 1.6 s its velocity
    is within 0.35 m/s. The filter starts from rest and weighs a centroid as noisy as the
    network's, so it is slower to call a walker than the slope (by about 0.3 s) and surer."""
    tr = GatherTracker(CFG)
    first = None
    for k in range(17):
        pts, eye, person = _crossing_scene(k, walk, side, vehicle_speed, scale, split)
        tr.update(pts, (float(eye[0]), float(eye[1])), k * DT_NS, (vehicle_speed, 0.0))
        if tr.moving_tracks() and first is None:
            first = k
            n_face = 41
            assert tr.moving_mask[n_face:].sum() == 0 and tr.moving_mask[:n_face].sum() >= n_face // 2
    assert first is not None and first <= 12
    near = [c for c, _v in tr.moving_tracks() if float(np.hypot(*(np.asarray(c) - person))) < 1.0]
    assert len(tr.moving_tracks()) == 1 and len(near) == 1
    (_c, v), = tr.moving_tracks()
    assert abs(v[0]) < 0.3 and abs(v[1] + side * walk) < 0.35
    states = tr.moving_states()
    assert len(states) == 1 and states[0][0] == 16 * DT_NS and states[0][3] >= 1


def test_segments_split_objects_by_bearing_and_range():
    eye = np.zeros(2)
    near = _face(np.array([3.0, 0.0]), 0.25, eye)
    far_behind = _face(np.array([6.0, 0.3]), 0.25, eye)  # same bearings, farther: hidden face
    side = _face(np.array([0.0, 4.0]), 0.25, eye)
    lab, n = segments(np.concatenate([near, far_behind, side]), (0.0, 0.0), CFG)
    assert n == 2
    a, b, c = lab[: len(near)], lab[len(near): len(near) + len(far_behind)], lab[len(near) + len(far_behind):]
    assert len(set(a.tolist())) == 1 and a[0] >= 0
    assert np.all(b == -1)  # behind the nearest range of its bearings: not a face
    assert len(set(c.tolist())) == 1 and c[0] >= 0 and c[0] != a[0]
    assert segments(np.zeros((0, 2)), (0.0, 0.0), CFG)[1] == 0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), radius=st.floats(0.2, 1.0), speed=st.floats(0.5, 3.0))
def test_still_points_block_like_static_ones(seed, radius, speed):
    """With zero velocity a moving point is a static one: the same free distance."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-8.0, 8.0, (30, 2))
    th = np.linspace(-1.4, 1.4, 29)
    static = free_distance(pts, th, radius, 2, 8.0)
    moving = free_distance_moving(pts, np.zeros_like(pts), th, radius, speed, 1e6, 2, 8.0)
    assert np.allclose(static, moving, atol=1e-9)


def test_a_crossing_person_blocks_only_when_it_gets_there_in_time():
    """A person 4 m ahead, 2 m to the left, walking right at 1 m/s reaches the path in 2 s:
    at 2 m/s the vehicle is there too (blocked short of 4 m); had it walked 4 m/s it would
    have crossed first (the path is free)."""
    person = np.tile([[4.0, -2.0]], (2, 1))
    slow = free_distance_moving(person, np.tile([[0.0, 1.0]], (2, 1)), np.array([0.0]), 0.55, 2.0, 3.0, 2, 8.0)
    fast = free_distance_moving(person, np.tile([[0.0, 4.0]], (2, 1)), np.array([0.0]), 0.55, 2.0, 3.0, 2, 8.0)
    assert slow[0] < 4.0
    assert fast[0] == 8.0


@pytest.mark.xfail(strict=True, reason="trunks whose faces merge and split in the view can make a "
                   "static track look moving (width jumps under track_width_jump_m); predict_s is off")
def test_merging_trunks_found_by_hypothesis_stay_static():
    """Found by hypothesis (speed 1.0, heading 0.75, scale 0.71875, seed 4353, trunks not kept
    apart): kept as the known limit of the tracker."""
    rng = np.random.default_rng(4353)
    objs = [np.array([rng.uniform(2.0, 7.0), rng.uniform(-4.0, 4.0)]) for _ in range(4)]
    vel = 1.0 * np.array([math.cos(0.75), math.sin(0.75)])
    tr = MotionTracker(CFG)
    moving = False
    for k in range(25):
        eye = vel * k * 0.1
        if min(float(np.hypot(*(c - eye))) for c in objs) < 1.0:
            break
        tr.update(_seen(objs, eye, 0.71875), (float(eye[0]), float(eye[1])), k * DT_NS, (float(vel[0]), float(vel[1])))
        moving = moving or bool(tr.moving_tracks())
    assert not moving


def test_merging_trunks_stay_static_for_the_gathering_tracker():
    """The case above (found by hypothesis for the slope tracker) with ``track_filter: gather``:
    each trunk's track gathers its own points whatever the segments merge, so none moves."""
    rng = np.random.default_rng(4353)
    objs = [np.array([rng.uniform(2.0, 7.0), rng.uniform(-4.0, 4.0)]) for _ in range(4)]
    vel = 1.0 * np.array([math.cos(0.75), math.sin(0.75)])
    tr = GatherTracker(CFG)
    frames = 0
    for k in range(25):
        eye = vel * k * 0.1
        if min(float(np.hypot(*(c - eye))) for c in objs) < 1.0:
            break
        tr.update(_seen(objs, eye, 0.71875), (float(eye[0]), float(eye[1])), k * DT_NS, (float(vel[0]), float(vel[1])))
        assert not tr.moving_tracks()
        frames += 1
    assert frames >= 10 and len(tr.tracks) >= 1  # tracked (not silent), and none moving


@settings(max_examples=100, deadline=None)
@given(
    centre=st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)),
    eye=st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)),
    velocity=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
    turn=st.floats(-math.pi, math.pi),
)
def test_cross_speed_is_the_speed_across_the_line_of_sight(centre, eye, velocity, turn):
    """Never more than the speed; the same for the scene turned about the vehicle; none for a
    velocity along the line of sight, all of it for one across it."""
    c, p, v = np.array(centre), np.array(eye), np.array(velocity)
    los = c - p
    if float(np.hypot(*los)) < 0.1:
        return
    s = cross_speed(c, v, (float(p[0]), float(p[1])))
    speed = float(np.hypot(*v))
    assert 0.0 <= s <= speed + 1e-9
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    assert cross_speed(p + rot @ los, rot @ v, (float(p[0]), float(p[1]))) == pytest.approx(s, abs=1e-9)
    u = los / np.hypot(*los)
    assert cross_speed(c, speed * u, (float(p[0]), float(p[1]))) == pytest.approx(0.0, abs=1e-9)
    assert cross_speed(c, speed * np.array([-u[1], u[0]]), (float(p[0]), float(p[1]))) == pytest.approx(speed, abs=1e-9)


def test_a_face_whose_range_drifts_is_no_walker_and_a_crossing_person_is():
    """``evade_min_cross_mps``: a trunk 5 m ahead whose range the network reads 0.8 m/s longer
    each second (the vehicle hovering) is a moving track, yet no walker; the person crossing
    the path (the scene above) is one."""
    cfg = CorridorConfig(predict_s=1.5, evade_min_cross_mps=0.4)
    eye, trunk = np.zeros(2), np.array([5.0, 1.0])
    tr = GatherTracker(cfg)
    moved = 0
    for k in range(30):
        tr.update(_seen([trunk], eye, 1.0 + 0.16 * k * 0.1), (0.0, 0.0), k * DT_NS, (0.0, 0.0))
        states = tr.moving_states()
        moved += bool(states)
        assert walker_states(states, (0.0, 0.0), cfg) == []
    assert moved >= 10  # the tracker calls it moving: the filter, not the tracker, keeps it out
    tr = GatherTracker(cfg)
    for k in range(17):
        pts, eye, _person = _crossing_scene(k, 1.2, 1.0, 1.0, 1.0)
        tr.update(pts, (float(eye[0]), float(eye[1])), k * DT_NS, (1.0, 0.0))
    walkers = walker_states(tr.moving_states(), (float(eye[0]), float(eye[1])), cfg)
    assert len(walkers) == 1
    assert len(walker_states(tr.moving_states(), (float(eye[0]), float(eye[1])),
                             cfg.model_copy(update={"evade_min_cross_mps": 2.0}))) == 0


def _beam_scene(k: int, speed: float, east_m: float, half_fov_deg: float, rng: np.random.Generator
                ) -> tuple[np.ndarray, np.ndarray]:
    """Frame ``k`` (10 Hz) of a static beam along the path, 4-10 m ahead and ``east_m`` to the
    side, from a vehicle flying north at ``speed``: the beam's face within the view (±
    ``half_fov_deg``) and the tracked range (8 m), every range 3 % noisy. The view's edge and
    the range cut slide along the beam as the vehicle flies: the part seen moves, the beam
    does not."""
    eye = np.array([speed * k * 0.1, 0.0])
    n = np.arange(4.0, 10.0, 0.05)
    pts = np.stack([n, np.full_like(n, east_m)], axis=1)
    d = pts - eye
    seen = (np.degrees(np.abs(np.arctan2(d[:, 1], d[:, 0]))) <= half_fov_deg) & (np.hypot(*d.T) <= 8.0)
    pts = pts[seen]
    return eye + (pts - eye) * (1.0 + rng.normal(0.0, 0.03, (len(pts), 1))), eye


def _beam_walker_frames(cfg: CorridorConfig, speed: float, east_m: float, seed: int) -> int:
    half = 55.0
    tr = GatherTracker(cfg)
    rng = np.random.default_rng(seed)
    frames = 0
    for k in range(60):
        pts, eye = _beam_scene(k, speed, east_m, half, rng)
        pos = (float(eye[0]), float(eye[1]))
        tr.update(pts, pos, k * DT_NS, (speed, 0.0), (0.0, math.radians(half)))
        frames += bool(walker_states(tr.moving_states(), pos, cfg))
    return frames


WALKER_CFG = CorridorConfig(evade_s=3.0, evade_min_fits=6, evade_min_cross_mps=0.6, track_filter="gather")


def test_a_beam_beside_the_path_makes_walkers_without_the_guards():
    """The failure the guards are for (obstacle_3d, held-out seed 44711: every flight met a
    false walker): the gathered part of a static beam slides along it with the view's edge."""
    assert _beam_walker_frames(WALKER_CFG, 1.0, 1.5, 0) >= 5


@settings(max_examples=40, deadline=None)
@given(speed=st.floats(0.8, 2.0), east_m=st.sampled_from([-2.5, -2.0, -1.5, 1.5, 2.0, 2.5]),
       seed=st.integers(0, 2**31 - 1))
@example(speed=1.3125, east_m=-1.5, seed=0)
def test_a_beam_beside_the_path_is_no_walker_with_the_guards(speed, east_m, seed):
    """``track_edge_deg`` 5 (a track with a point within 5° of the view's edge makes no fast fit)
    and ``track_wide_m`` 1.5 (nor one whose points lie in a segment wider than 1.5 m): the beam's
    sliding cut never becomes a walker. The example is hypothesis' find against the edge guard
    alone: 2.7 m from the beam's far end, 33° off the nose, the gathered part of the beam 0.2 m
    inside the 5° slid north at 1.26 m/s; the beam's segment was wider than 1.5 m."""
    cfg = WALKER_CFG.model_copy(update={"track_edge_deg": 5.0, "track_wide_m": 1.5})
    assert _beam_walker_frames(cfg, speed, east_m, seed) == 0


@settings(max_examples=30, deadline=None)
@given(walk=st.floats(0.9, 1.6), side=st.sampled_from([-1.0, 1.0]), vehicle_speed=st.floats(0.0, 1.5),
       scale=st.floats(0.9, 1.1), split=st.booleans())
def test_the_crossing_person_is_still_a_walker_with_the_guards(walk, side, vehicle_speed, scale, split):
    """The guards cost the crossing person (the scene above, inside a 150° view) nothing: it is a
    walker after 1.6 s with ``track_edge_deg`` 5 and ``track_wide_m`` 1.5, as without them."""
    cfg = WALKER_CFG.model_copy(update={"track_edge_deg": 5.0, "track_wide_m": 1.5})
    tr = GatherTracker(cfg)
    for k in range(17):
        pts, eye, person = _crossing_scene(k, walk, side, vehicle_speed, scale, split)
        tr.update(pts, (float(eye[0]), float(eye[1])), k * DT_NS, (vehicle_speed, 0.0), (0.0, math.radians(75.0)))
    walkers = walker_states(tr.moving_states(), (float(eye[0]), float(eye[1])), cfg)
    assert len(walkers) == 1 and float(np.hypot(*(walkers[0][1] - person))) < 1.0


def test_in_wide_segment_looks_at_the_whole_segment_of_the_gathered_points():
    """``track_wide_m``: a track that gathered 0.5 m of a 3 m beam lies in a wide segment; one on
    a 0.5 m person does not; points in no segment (label −1) never count."""
    eye = np.zeros(2)
    beam = np.stack([np.full(61, 4.0), np.linspace(-1.5, 1.5, 61)], axis=1)
    lab, _n = segments(beam, (0.0, 0.0), CFG)
    gathered = np.abs(beam[:, 1]) < 0.25
    assert in_wide_segment(beam, lab, gathered, 1.5)
    assert not in_wide_segment(beam, lab, gathered, 3.5)
    person = _face(np.array([4.0, 0.0]), 0.25, eye)
    lab_p, _ = segments(person, (0.0, 0.0), CFG)
    assert not in_wide_segment(person, lab_p, np.ones(len(person), dtype=bool), 1.5)
    assert not in_wide_segment(beam, np.full(len(beam), -1, dtype=np.int32), gathered, 0.1)
