"""The crossing guard (avoidance/crossing.py): a walker on a collision course is found well before
contact however far its range reads, static trunks never are, and its barriers leave the headings
behind the walker free while the corridor law then chooses one of them."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from avoidance.config import AvoidConfig, CorridorConfig
from avoidance.corridor import CorridorPlanner, free_distance
from avoidance.crossing import CrossingGuard, static_drift

CFG = CorridorConfig(cross_hold_s=1.5)
DT_S = 0.1  # 10 Hz, the scenarios' frame rate


def _face(centre: np.ndarray, radius: float, eye: np.ndarray, n: int = 21) -> np.ndarray:
    """Points on the half of a circle that faces ``eye``."""
    to_eye = math.atan2(eye[1] - centre[1], eye[0] - centre[0])
    a = to_eye + np.linspace(-1.2, 1.2, n)
    return centre + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _fly(objs, vel: np.ndarray, scale: float, duration_s: float, jitter: float = 0.0, seed: int = 0,
         radius: float = 0.25):
    """Fly the vehicle from the origin at ``vel``; ``objs`` are (start, velocity) pairs seen with
    every range ``scale`` times the truth (times 1 + ``jitter`` * N(0, 1) per frame). Returns
    the first time a threat was flagged (None: never) and the guard."""
    rng = np.random.default_rng(seed)
    g = CrossingGuard(CFG)
    first = None
    for i in range(int(round(duration_s / DT_S))):
        t = i * DT_S
        eye = vel * t
        pts = []
        for c0, w in objs:
            k = scale * (1.0 + jitter * float(rng.standard_normal()))
            pts.append(eye + k * (_face(np.asarray(c0) + np.asarray(w) * t, radius, eye) - eye))
        g.update(np.concatenate(pts), (float(eye[0]), float(eye[1])), int(round(t * 1e9)), (float(vel[0]), float(vel[1])))
        if g.threats and first is None:
            first = t
    return first, g


def _walker(v_h: float, heading: float, v_p: float, side: int, contact_s: float):
    """A walker crossing the vehicle's line of flight at ``v_p``, perpendicular to it, from the
    ``side`` (+1: right of the velocity), meeting the vehicle at ``contact_s``."""
    u = np.array([math.cos(heading), math.sin(heading)])
    right = np.array([-math.sin(heading), math.cos(heading)])  # right of the velocity (NED: north, east)
    w = -side * v_p * right
    start = v_h * u * contact_s - w * contact_s
    return start, w, u


@settings(max_examples=40, deadline=None)
@given(
    v_h=st.floats(1.5, 2.0),
    heading=st.floats(-math.pi, math.pi),
    v_p=st.floats(0.9, 1.6),
    side=st.sampled_from([-1, 1]),
    scale=st.floats(0.7, 1.5),
    contact_s=st.floats(3.0, 3.5),
)
def test_a_walker_on_a_collision_course_is_found_before_contact(v_h, heading, v_p, side, scale, contact_s):
    """Ranges read up to 1.5x far: the walker is flagged at least 1.2 s before contact (a vehicle
    at 2 m/s turns 40 deg in 0.5 s)."""
    start, w, u = _walker(v_h, heading, v_p, side, contact_s)
    first, _ = _fly([(start, w)], v_h * u, scale, contact_s)
    assert first is not None and first <= contact_s - 1.2, first


@settings(max_examples=40, deadline=None)
@given(
    speed=st.floats(0.5, 2.0),
    heading=st.floats(-math.pi, math.pi),
    scale=st.floats(0.7, 1.5),
    jitter=st.floats(0.0, 0.1),
    seed=st.integers(0, 2**31 - 1),
)
def test_static_trunks_are_never_threats(speed, heading, scale, jitter, seed):
    """Four trunks, at least 1.5 m apart, 2-8 m ahead and beside, ranges read 0.7-1.5x and
    noisy from frame to frame by up to 10 %: none is ever flagged while the vehicle flies
    past them for 2 s."""
    rng = np.random.default_rng(seed)
    u = np.array([math.cos(heading), math.sin(heading)])
    left = np.array([-u[1], u[0]])
    objs: list[np.ndarray] = []
    while len(objs) < 4:
        c = rng.uniform(4.0, 9.0) * u + rng.uniform(-4.0, 4.0) * left
        if all(float(np.hypot(*(c - o))) >= 1.5 for o in objs) and abs(float(np.dot(c, left))) >= 0.6:
            objs.append(c)
    first, _ = _fly([(c, np.zeros(2)) for c in objs], speed * u, scale, 2.0, jitter, seed, radius=0.15)
    assert first is None, first


def test_static_drift_points_away_from_the_velocity():
    """A static point right of the velocity drifts further right (azimuth grows, NED), and
    left of it further left; dead ahead it does not drift."""
    assert static_drift(math.radians(30), 4.0, (2.0, 0.0)) > 0
    assert static_drift(math.radians(-30), 4.0, (2.0, 0.0)) < 0
    assert abs(static_drift(0.0, 4.0, (2.0, 0.0))) < 1e-12
    # a range read k times too far divides the drift by k
    assert math.isclose(static_drift(0.5, 6.0, (1.0, 1.0)), static_drift(0.5, 3.0, (1.0, 1.0)) / 2.0)


@settings(max_examples=40, deadline=None)
@given(
    v_p=st.floats(0.9, 1.6),
    side=st.sampled_from([-1, 1]),
    scale=st.floats(1.0, 1.5),
    contact_s=st.floats(3.0, 3.5),
)
def test_the_barrier_blocks_the_front_of_the_walker_and_the_law_turns_behind_it(v_p, side, scale, contact_s):
    """Flying north at 2 m/s, ranges read 1.0-1.5x far (people read far): when the walker is
    first flagged, the heading straight ahead meets its barrier nearer than the law's required
    3 m, the headings 25-45 deg behind its bearing do not meet it at all; and the corridor law,
    given the barrier and the walker's face, with the goal straight ahead, turns toward the
    walker's side (behind it)."""
    v_h = 2.0
    start, w, u = _walker(v_h, 0.0, v_p, side, contact_s)
    g = CrossingGuard(CFG)
    for i in range(int(round(contact_s / DT_S))):
        t = i * DT_S
        eye = v_h * u * t
        walker = start + w * t
        face = eye + scale * (_face(walker, 0.25, eye) - eye)
        b = g.update(face, (float(eye[0]), float(eye[1])), int(round(t * 1e9)), (v_h, 0.0))
        if g.threats:
            break
    assert g.threats and t <= contact_s - 1.2
    b_body, face_body, walker_body = b - eye, face - eye, walker - eye  # yaw 0: body (fwd, right) = NED offsets
    bearing = math.atan2(walker_body[1], walker_body[0])  # + right
    ahead = free_distance(b_body, np.array([0.0]), CFG.radius_m, CFG.block_k, CFG.lookahead_m)[0]
    assert ahead < CFG.required_free_m, ahead
    behind = bearing + side * np.radians(np.arange(25.0, 46.0, 5.0))
    free_behind = free_distance(b_body, behind, 0.0, 1, CFG.lookahead_m)
    assert np.all(free_behind >= CFG.lookahead_m - 1e-9), free_behind
    planner = CorridorPlanner(CFG, AvoidConfig(), math.radians(56.0))
    cmd = planner.step(face_body, (0.0, 0.0), 0.0, (20.0, 0.0), 10**9, (v_h, 0.0), barrier_fr=b_body)
    assert not cmd.blocked
    assert side * cmd.chosen_rad > side * bearing, (math.degrees(cmd.chosen_rad), math.degrees(bearing))
