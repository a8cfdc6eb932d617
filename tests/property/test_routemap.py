"""Properties of the route over the remembered map (avoidance/routemap.py; ``corridor.route_cell_m``).

The scenes are walls (lines of points a depth camera sees on their near faces) in NED; the vehicle
looks at them from the west, heading east, as narrow_passage's vehicle does.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from avoidance.config import load_config
from avoidance.corridor import CorridorPlanner
from avoidance.routemap import RouteMap

FAST = settings(max_examples=40, deadline=None)
SHIPPED = load_config()
ROUTE_CC = SHIPPED.corridor.model_copy(update={"route_cell_m": 0.25})
VIEW_HALF = math.radians(56.0)
EAST = math.pi / 2


def route_map() -> RouteMap:
    c = ROUTE_CC
    return RouteMap(c.route_cell_m, c.route_margin_m, c.route_hits, c.route_hit_cap, c.route_clear,
                    c.route_radius_m, c.route_soft_m, c.route_soft_cost, c.route_lookahead_m, c.route_range_m)


def wall_ne(east_m: float, gap_north_m: float, gap_m: float = 1.6, half_len_m: float = 12.5) -> np.ndarray:
    """Points along a wall's west face at ``east_m``, with one gap centred at ``gap_north_m``."""
    n = np.arange(-half_len_m, half_len_m, 0.05)
    n = n[np.abs(n - gap_north_m) > gap_m / 2]
    return np.stack([n, np.full_like(n, east_m)], axis=1)


def body_view(pts_ne: np.ndarray, pos: tuple[float, float], yaw: float) -> np.ndarray:
    """The points a camera at ``pos`` with heading ``yaw`` sees (body frame, forward/right),
    within the view and the map's range."""
    dn, de = pts_ne[:, 0] - pos[0], pts_ne[:, 1] - pos[1]
    c, s = math.cos(yaw), math.sin(yaw)
    fr = np.stack([dn * c + de * s, -dn * s + de * c], axis=1)
    brg = np.arctan2(fr[:, 1], fr[:, 0])
    keep = (np.abs(brg) < VIEW_HALF) & (np.hypot(fr[:, 0], fr[:, 1]) < ROUTE_CC.route_range_m) & (fr[:, 0] > 0)
    return fr[keep]


def fly_along(m: RouteMap, wall: np.ndarray, east_m: float, goal: tuple[float, float]) -> None:
    """Frames from a vehicle that flew along the wall at ``east_m``, facing it (three per 2 m)."""
    for north in np.arange(-12.0, 12.1, 2.0):
        pos = (float(north), east_m)
        for _ in range(3):
            m.update(body_view(wall, pos, EAST), pos, EAST, goal, VIEW_HALF)


@FAST
@given(st.floats(-6.0, 6.0), st.floats(-3.0, 3.0), st.floats(2.0, 4.5))
def test_the_route_goes_through_a_gap_it_has_seen(gap_north: float, north: float, dist: float) -> None:
    wall = wall_ne(10.0, gap_north)
    pos = (north, 10.0 - dist)
    goal = (0.0, 21.0)
    m = route_map()
    fly_along(m, wall, 10.0 - dist, goal)
    b = m.bearing(pos)
    assert b is not None
    path = m.last_path_ne
    # the path crosses the wall's line inside the gap, not round the wall's end
    k = int(np.argmax(path[:, 1] >= 10.0))
    assert path[k, 1] >= 10.0 and abs(path[k, 0] - gap_north) < 0.8
    # and the bearing leans toward the gap
    if abs(gap_north - north) > 1.0:
        assert math.copysign(1.0, math.cos(b)) == math.copysign(1.0, gap_north - north)


def test_nothing_seen_gives_no_route_and_the_law_is_unchanged() -> None:
    on = CorridorPlanner(ROUTE_CC, SHIPPED.avoid, VIEW_HALF)
    off = CorridorPlanner(SHIPPED.corridor, SHIPPED.avoid, VIEW_HALF)
    pts = np.array([[6.0, 0.3], [6.0, 0.35], [6.1, 0.4]])  # two frames' worth is not yet occupied
    a = on.step(pts, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
    b = off.step(pts, (0.0, 0.0), 0.0, (20.0, 0.0), 1_000_000_000)
    assert on.route_bearing_prev is None
    assert (a.course_rad, a.speed_mps) == (b.course_rad, b.speed_mps)


@FAST
@given(st.floats(2.0, 5.0), st.floats(-0.8, 0.8), st.integers(1, 2))
def test_a_reading_seen_in_fewer_frames_than_route_hits_never_blocks(d: float, bearing: float, frames: int) -> None:
    m = route_map()
    pt = np.array([[d * math.cos(bearing), d * math.sin(bearing)]])
    for _ in range(frames):
        m.update(pt, (0.0, 0.0), 0.0, (20.0, 0.0), VIEW_HALF)
    assert not m.occupied().any()


@FAST
@given(st.floats(2.0, 5.0), st.floats(-0.6, 0.6))
@example(d=2.0, bearing=0.5)  # found by hypothesis: the point's own cell was cleared (its centre is off the point's bin)
def test_an_occupied_cell_is_erased_once_the_view_sees_through_it(d: float, bearing: float) -> None:
    m = route_map()
    pt = np.array([[d * math.cos(bearing), d * math.sin(bearing)]])
    for _ in range(6):
        m.update(pt, (0.0, 0.0), 0.0, (20.0, 0.0), VIEW_HALF)
    assert m.occupied().any()
    # the same view now shows a surface 2 m beyond it, on the same bearing
    beyond = pt * (d + 2.0) / d
    frames = 0
    while m.occupied().any():
        m.update(beyond, (0.0, 0.0), 0.0, (20.0, 0.0), VIEW_HALF)
        frames += 1
        assert frames <= 10
    # a surface seen in as many frames as it took to build it is gone within as many
    assert frames <= math.ceil(6 / ROUTE_CC.route_clear)


def test_a_route_far_to_the_side_stops_the_vehicle_and_turns_it_toward_the_route() -> None:
    p = CorridorPlanner(ROUTE_CC, SHIPPED.avoid, VIEW_HALF)
    wall = wall_ne(2.0, -4.0, half_len_m=12.5)  # heading east, 2 m from a wall whose gap is 4 m to the left
    pos = (0.0, 0.0)
    cmd = None
    for k in range(5):
        cmd = p.step(body_view(wall, pos, EAST), pos, EAST, (0.0, 21.0), 1_000_000_000 + k * 100_000_000)
    assert cmd is not None and p.route_bearing_prev is not None
    rel = (p.route_bearing_prev - EAST + math.pi) % (2 * math.pi) - math.pi
    if abs(rel) > math.radians(ROUTE_CC.route_turn_deg):
        assert cmd.speed_mps == 0.0 or cmd.blocked
        turn = (cmd.course_rad - EAST + math.pi) % (2 * math.pi) - math.pi
        assert math.copysign(1.0, turn) == math.copysign(1.0, rel) and abs(turn) > math.radians(10)


def test_the_route_keeps_its_side_of_a_wall_when_the_other_becomes_marginally_shorter() -> None:
    m = route_map()
    goal = (0.0, 21.0)
    wall = wall_ne(10.0, gap_north_m=100.0, half_len_m=6.0)  # no gap: round its north or south end
    fly_along(m, wall, 6.0, goal)
    pos = (0.4, 6.0)  # a little north of the middle: the north end is shorter
    b0 = m.bearing(pos)
    assert b0 is not None and math.cos(b0) > 0  # north
    pos2 = (-0.1, 6.0)  # now a little south of the middle: the south end is marginally shorter
    b1 = m.bearing(pos2)
    assert b1 is not None and math.cos(b1) > 0  # still north: the route does not flip
    pos3 = (-3.5, 6.0)  # far south: the south end is much shorter, and the route switches
    b2 = m.bearing(pos3)
    assert b2 is not None and math.cos(b2) < 0
