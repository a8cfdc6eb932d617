"""Walkers met by a velocity search (avoidance/evade.py): the command is kept when it keeps
every walker clear, replaced by a velocity that does when the walker is on a collision course,
never faster than the static obstacles allow, mirrored for a mirrored walker; walkers lost by
the tracker are kept for a while, walking on."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from avoidance.config import AvoidConfig, CorridorConfig
from avoidance.corridor import CorridorPlanner
from avoidance.evade import (
    EvadeParams,
    WalkerMemory,
    candidate_velocities,
    clearances,
    displacement,
    evade,
    velocity_hypotheses,
)

P = EvadeParams()


def _free_everywhere(b: np.ndarray) -> np.ndarray:
    return np.full(len(b), P.v_max_mps)


def _crossing(v_h: float, v_p: float, t_meet: float, side: int) -> tuple[np.ndarray, np.ndarray]:
    """A walker that meets a vehicle flying straight ahead at ``v_h`` in ``t_meet`` s: it walks
    across at ``v_p`` from ``side`` (+1 right, −1 left). Body frame (forward, right)."""
    meet = np.array([v_h * t_meet, 0.0])
    vel = np.array([0.0, -side * v_p])
    return (meet - vel * t_meet)[None, :], vel[None, :]


def test_displacement_holds_then_approaches_the_command() -> None:
    """During the reaction time the vehicle keeps its velocity; after it, its velocity tends
    to the command (first order), so the displacement's slope does too."""
    v0, u = np.array([2.0, 0.0]), np.array([0.0, 1.0])
    t = np.array([0.0, 0.3, 10.0, 10.1])
    x = displacement(v0, u[None, :], t, 0.3, 0.6)[0]
    assert np.allclose(x[0], 0.0)
    assert np.allclose(x[1], v0 * 0.3)
    assert np.allclose((x[3] - x[2]) / 0.1, u, atol=1e-6)


def test_no_walkers_keeps_the_command() -> None:
    assert evade(np.array([2.0, 0.0]), np.array([2.0, 0.0]), np.zeros((0, 2)), np.zeros((0, 2)),
                 _free_everywhere, P) is None


@settings(max_examples=60, deadline=None)
@given(v_h=st.floats(1.0, 2.0), v_p=st.floats(0.9, 1.6), t_meet=st.floats(1.6, 3.0), side=st.sampled_from([-1, 1]))
def test_a_walker_on_a_collision_course_is_kept_clear(v_h: float, v_p: float, t_meet: float, side: int) -> None:
    """Flying straight on meets the walker; the replacement keeps it clear over the horizon
    (checked again by simulating it) and differs from the command."""
    wp, wv = _crossing(v_h, v_p, t_meet, side)
    u_cmd = np.array([v_h, 0.0])
    assert clearances(u_cmd[None, :], u_cmd, wp, wv, P)[0] < 0.0
    out = evade(u_cmd, u_cmd, wp, wv, _free_everywhere, P)
    assert out is not None
    u, clear = out
    assert clear >= 0.0
    assert math.isclose(clear, float(clearances(u[None, :], u_cmd, wp, wv, P)[0]), abs_tol=1e-9)
    assert float(np.hypot(*(u - u_cmd))) > 0.1


@settings(max_examples=60, deadline=None)
@given(v_h=st.floats(1.0, 2.0), v_p=st.floats(0.9, 1.6), ahead=st.floats(2.5, 4.0), side=st.sampled_from([-1, 1]))
def test_a_walker_that_crosses_behind_changes_nothing(v_h: float, v_p: float, ahead: float, side: int) -> None:
    """A walker walking away from the line of flight, or one that crossed it already, is no
    reason to change the command."""
    wp = np.array([[ahead, side * 1.5]])
    wv = np.array([[0.0, side * v_p]])  # walking away from the line of flight
    u = np.array([v_h, 0.0])
    assert evade(u, u, wp, wv, _free_everywhere, P) is None


@settings(max_examples=60, deadline=None)
@given(v_h=st.floats(1.0, 2.0), v_p=st.floats(0.9, 1.6), t_meet=st.floats(0.8, 3.0), side=st.sampled_from([-1, 1]),
       cap=st.floats(0.0, 2.0), sector=st.floats(0.2, 3.0))
def test_never_faster_than_the_static_obstacles_allow(v_h: float, v_p: float, t_meet: float, side: int,
                                                      cap: float, sector: float) -> None:
    """Whatever the walker, the velocity chosen is no faster than ``max_speed`` along its
    bearing (here: ``cap`` within ``sector`` rad of the nose, nothing elsewhere): hovering is
    always allowed."""
    wp, wv = _crossing(v_h, v_p, t_meet, side)

    def max_speed(b: np.ndarray) -> np.ndarray:
        return np.where(np.abs(b) <= sector, cap, 0.0)

    u_cmd = np.array([v_h, 0.0])
    out = evade(u_cmd, u_cmd, wp, wv, max_speed, P)
    if out is None:
        return
    u, _ = out
    s = float(np.hypot(*u))
    if s > 1e-9:
        assert s <= float(max_speed(np.array([math.atan2(u[1], u[0])]))[0]) + 1e-9


@settings(max_examples=60, deadline=None)
@given(v_h=st.floats(1.0, 2.0), v_p=st.floats(0.9, 1.6), t_meet=st.floats(0.8, 3.0))
@example(v_h=1.5, v_p=1.5, t_meet=1.5)  # found by hypothesis: cos/sin round-off made the candidates asymmetric
def test_a_mirrored_walker_gives_the_mirrored_velocity(v_h: float, v_p: float, t_meet: float) -> None:
    """The candidates are symmetric about the nose, so a walker from the left gives the mirror
    of the answer to one from the right, unless two mirrored candidates tie exactly."""
    u_cmd = np.array([v_h, 0.0])
    outs = []
    for side in (1, -1):
        wp, wv = _crossing(v_h, v_p, t_meet, side)
        outs.append(evade(u_cmd, u_cmd, wp, wv, _free_everywhere, P))
    a, b = outs
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    assert math.isclose(a[1], b[1], abs_tol=1e-9)
    mirrored = np.array([a[0][0], -a[0][1]])
    if not np.allclose(mirrored, b[0], atol=1e-9):
        # an exact tie between mirrored candidates: both must be equally near the command
        assert math.isclose(float(np.hypot(*(a[0] - u_cmd))), float(np.hypot(*(b[0] - u_cmd))), abs_tol=1e-9)


def test_candidates_are_symmetric_about_the_nose() -> None:
    c = candidate_velocities(P)
    m = c * np.array([1.0, -1.0])
    for row in m:
        assert np.min(np.hypot(*(c - row).T)) < 1e-9


def test_walker_memory_keeps_a_lost_walker_walking_then_drops_it() -> None:
    mem = WalkerMemory(coast_s=1.0)
    c, v = np.array([5.0, 0.0]), np.array([0.0, 1.0])
    cs, vs = mem.update([(0, c, v)], 0)
    assert np.allclose(cs, [c])
    cs, vs = mem.update([], 500_000_000)  # lost: extrapolated
    assert np.allclose(cs, [[5.0, 0.5]]) and np.allclose(vs, [v])
    # a track of this frame that continues it replaces it (no double)
    cs, _ = mem.update([(600_000_000, np.array([5.0, 0.65]), v)], 600_000_000)
    assert len(cs) == 1 and np.allclose(cs, [[5.0, 0.65]])
    cs, _ = mem.update([], 1_700_000_000)  # lost for longer than coast_s
    assert len(cs) == 0


def test_the_planner_changes_its_command_only_for_a_walker_in_its_way() -> None:
    """The corridor law with ``evade_s``: open field, goal ahead; a walker on a collision
    course changes the commanded velocity, the same walker walking away does not, and with
    ``evade_s: 0`` nothing does."""
    avoid = AvoidConfig()
    wp, wv = _crossing(2.0, 1.3, 2.0, 1)

    def command(cfg: CorridorConfig, walkers: tuple[np.ndarray, np.ndarray] | None) -> tuple[float, float]:
        pl = CorridorPlanner(cfg, avoid, math.radians(56.0))
        cmd = pl.step(np.zeros((0, 2)), (0.0, 0.0), 0.0, (30.0, 0.0), 0, (2.0, 0.0), None, None, walkers)
        return cmd.speed_mps, cmd.velocity_course_rad

    on = CorridorConfig(evade_s=3.0)
    base = command(on, None)
    assert command(CorridorConfig(), (wp, wv)) == base
    assert command(on, (wp, -wv)) == base
    assert command(on, (wp, wv)) != base


@settings(max_examples=60, deadline=None)
@given(v_h=st.floats(1.0, 2.0), v_p=st.floats(0.9, 1.6), t_meet=st.floats(1.0, 3.0), side=st.sampled_from([-1, 1]),
       gain=st.floats(0.1, 3.0))
def test_a_clearance_gain_never_gives_a_narrower_berth(v_h: float, v_p: float, t_meet: float, side: int,
                                                       gain: float) -> None:
    """``clear_gain`` trades deviation from the command for clearance: the berth it gives
    (clearance up to ``clear_cap_m``) is never narrower than without it."""
    wp, wv = _crossing(v_h, v_p, t_meet, side)
    u_cmd = np.array([v_h, 0.0])
    plain = evade(u_cmd, u_cmd, wp, wv, _free_everywhere, P)
    wide = evade(u_cmd, u_cmd, wp, wv, _free_everywhere, EvadeParams(clear_gain=gain))
    assert (plain is None) == (wide is None)
    if plain is None or wide is None or plain[1] < 0.0:
        return
    assert min(wide[1], P.clear_cap_m) >= min(plain[1], P.clear_cap_m) - 1e-9


@settings(max_examples=60, deadline=None)
@given(v_h=st.floats(0.5, 2.0), v_p=st.floats(0.9, 1.6), t_meet=st.floats(0.5, 3.0), side=st.sampled_from([-1, 1]),
       e=st.floats(0.05, 0.5), a=st.floats(0.0, 40.0))
def test_velocity_errors_never_widen_the_clearance(v_h: float, v_p: float, t_meet: float, side: int,
                                                  e: float, a: float) -> None:
    """With a walker's speed and heading errors the clearance is the least over its velocity
    hypotheses, and the track's own velocity is one of them: never more than without."""
    wp, wv = _crossing(v_h, v_p, t_meet, side)
    cands = candidate_velocities(P)
    plain = clearances(cands, np.array([v_h, 0.0]), wp, wv, P)
    wide = clearances(cands, np.array([v_h, 0.0]), wp, wv, EvadeParams(speed_error=e, heading_error_deg=a))
    assert np.all(wide <= plain + 1e-12)


@settings(max_examples=60, deadline=None)
@given(v_h=st.floats(1.0, 2.0), v_p=st.floats(0.9, 1.6), t_meet=st.floats(0.8, 3.0), side=st.sampled_from([-1, 1]),
       e=st.floats(0.1, 0.4))
def test_an_evasion_with_a_speed_error_clears_the_faster_and_the_slower_walker(
        v_h: float, v_p: float, t_meet: float, side: int, e: float) -> None:
    """The velocity chosen with ``speed_error`` e keeps the walker clear whether it walks at
    its track's speed, (1 − e) or (1 + e) times it, whenever some candidate does."""
    wp, wv = _crossing(v_h, v_p, t_meet, side)
    u_cmd = np.array([v_h, 0.0])
    p = EvadeParams(speed_error=e)
    out = evade(u_cmd, u_cmd, wp, wv, _free_everywhere, p)
    if out is None:
        for k in (1.0 - e, 1.0, 1.0 + e):
            assert clearances(u_cmd[None, :], u_cmd, wp, k * wv, P)[0] >= 0.0
        return
    u, clear = out
    if clear < 0.0:
        return  # no candidate keeps it clear: the clearest is flown
    for k in (1.0 - e, 1.0, 1.0 + e):
        assert clearances(u[None, :], u_cmd, wp, k * wv, P)[0] >= -1e-9


@settings(max_examples=40, deadline=None)
@given(v_h=st.floats(1.0, 2.0), v_p=st.floats(0.9, 1.6), t_meet=st.floats(0.8, 3.0), e=st.floats(0.1, 0.4),
       a=st.floats(5.0, 30.0))
def test_velocity_errors_keep_a_mirrored_walker_mirrored(v_h: float, v_p: float, t_meet: float, e: float,
                                                        a: float) -> None:
    """The heading error turns the walker both ways, so the answer to a walker from the left
    is still the mirror of the answer to one from the right (or an exact tie)."""
    p = EvadeParams(speed_error=e, heading_error_deg=a)
    u_cmd = np.array([v_h, 0.0])
    outs = [evade(u_cmd, u_cmd, *_crossing(v_h, v_p, t_meet, side), _free_everywhere, p) for side in (1, -1)]
    a_out, b_out = outs
    assert (a_out is None) == (b_out is None)
    if a_out is None or b_out is None:
        return
    assert math.isclose(a_out[1], b_out[1], abs_tol=1e-9)
    mirrored = np.array([a_out[0][0], -a_out[0][1]])
    if not np.allclose(mirrored, b_out[0], atol=1e-9):
        assert math.isclose(float(np.hypot(*(a_out[0] - u_cmd))), float(np.hypot(*(b_out[0] - u_cmd))), abs_tol=1e-9)


def test_velocity_hypotheses_are_the_scaled_and_turned_track_velocities() -> None:
    wp, wv = np.array([[3.0, 1.0]]), np.array([[0.0, -1.2]])
    same_p, same_v = velocity_hypotheses(wp, wv, 0.0, 0.0)
    assert same_p is wp and same_v is wv
    hp, hv = velocity_hypotheses(wp, wv, 0.25, 20.0)
    assert hp.shape == (9, 2) and np.all(hp == wp)
    speeds = sorted({round(float(np.hypot(*v)), 9) for v in hv})
    assert speeds == [round(1.2 * 0.75, 9), 1.2, round(1.2 * 1.25, 9)]
    turns = sorted({round(math.degrees(math.atan2(v[1], v[0])) + 90.0, 6) for v in hv})
    assert turns == [-20.0, 0.0, 20.0]
