"""How a collision happened (hil.checks.contact_geometry): bearings off the nose and the
velocity, sectors, closing speed; rotating the scene changes none of them, mirroring negates them."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hil.checks import contact_geometry
from hil.record.record import Collision


def _record(contact_xy: tuple[float, float] | None, yaw_deg: float, v_xy: tuple[float, float],
            p_xy: tuple[float, float] = (0.0, 0.0)) -> SimpleNamespace:
    h = math.radians(yaw_deg) / 2
    t = np.array([0, 100_000_000, 200_000_000], dtype=np.int64)
    cols = [] if contact_xy is None else [Collision(150_000_000, (contact_xy[0], contact_xy[1], 1.5), "tree #3")]
    return SimpleNamespace(
        t_ns=t, collisions=cols,
        truth_position_enu=np.tile([p_xy[0], p_xy[1], 1.5], (3, 1)),
        truth_velocity_enu=np.tile([v_xy[0], v_xy[1], 0.0], (3, 1)),
        truth_quat_xyzw=np.tile([0.0, 0.0, math.sin(h), math.cos(h)], (3, 1)),
    )


def test_no_contact_no_geometry() -> None:
    assert contact_geometry(_record(None, 0.0, (1.0, 0.0))) is None


def test_a_trunk_beside_the_nose_is_a_side_contact_brushed_not_flown_into() -> None:
    g = contact_geometry(_record((0.0, 0.3), 0.0, (2.0, 0.0)))  # nose east, contact to the north = left
    assert g is not None
    assert g["bearing_nose_deg"] == pytest.approx(90.0) and g["sector"] == "side"
    assert g["bearing_velocity_deg"] == pytest.approx(90.0)
    assert g["closing_mps"] == pytest.approx(0.0, abs=1e-9) and g["speed_mps"] == pytest.approx(2.0)
    assert g["other"] == "tree #3" and g["t_s"] == pytest.approx(0.15)


def test_the_state_at_the_contact_is_the_one_before_it() -> None:
    rec = _record((0.3, 0.0), 90.0, (0.0, 1.0))  # nose north
    rec.truth_velocity_enu[2] = [5.0, 5.0, 0.0]  # after the contact (t = 0.2 s): not read
    g = contact_geometry(rec)
    assert g is not None and g["speed_mps"] == pytest.approx(1.0)
    assert g["bearing_nose_deg"] == pytest.approx(-90.0)  # east of a north nose is to the right


def test_flown_into_ahead_and_hit_from_behind() -> None:
    ahead = contact_geometry(_record((0.0, 0.3), 90.0, (0.0, 1.0)))
    assert ahead is not None and ahead["sector"] == "front" and ahead["closing_mps"] == pytest.approx(1.0)
    behind = contact_geometry(_record((-0.3, -0.05), 0.0, (1.5, 0.0)))
    assert behind is not None and behind["sector"] == "rear" and behind["closing_mps"] < 0


def test_hovering_has_no_velocity_bearing_and_a_central_contact_no_sector() -> None:
    g = contact_geometry(_record((0.2, 0.2), 0.0, (0.05, 0.0)))
    assert g is not None and g["bearing_velocity_deg"] is None and g["bearing_nose_deg"] == pytest.approx(45.0)
    assert g["sector"] == "front"  # 45 deg is still front
    c = contact_geometry(_record((0.0, 0.0), 0.0, (1.0, 0.0)))
    assert c is not None and c["sector"] is None and c["bearing_nose_deg"] is None and c["closing_mps"] is None


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@settings(max_examples=80, deadline=None)
@given(bearing=st.floats(-179.0, 179.0), yaw=st.floats(-180.0, 180.0), vdir=st.floats(-180.0, 180.0),
       speed=st.floats(0.2, 3.0), r=st.floats(0.1, 0.6), rot=st.floats(-180.0, 180.0),
       px=st.floats(-10.0, 10.0), py=st.floats(-10.0, 10.0))
@example(bearing=0.0, yaw=179.9, vdir=0.0, speed=1.0, r=0.3, rot=0.2, px=0.0, py=0.0)
def test_rotation_changes_nothing_and_mirroring_negates_the_bearings(
        bearing: float, yaw: float, vdir: float, speed: float, r: float, rot: float, px: float, py: float) -> None:
    def scene(rot_deg: float, mirror: bool) -> dict:
        s = -1.0 if mirror else 1.0
        y, b, vd = s * yaw + rot_deg, s * (yaw + bearing) + rot_deg, s * (yaw + vdir) + rot_deg
        c = (px + r * math.cos(math.radians(b)), py + r * math.sin(math.radians(b)))
        v = (speed * math.cos(math.radians(vd)), speed * math.sin(math.radians(vd)))
        g = contact_geometry(_record(c, y, v, (px, py)))
        assert g is not None
        return g

    a, b, m = scene(0.0, False), scene(rot, False), scene(0.0, True)
    assert abs(_wrap(a["bearing_nose_deg"] - bearing)) <= 0.11
    assert abs(_wrap(a["bearing_velocity_deg"] - (bearing - vdir))) <= 0.11
    assert a["closing_mps"] == pytest.approx(speed * math.cos(math.radians(bearing - vdir)), abs=2e-3)
    for k in ("bearing_nose_deg", "bearing_velocity_deg"):
        assert abs(_wrap(a[k] - b[k])) <= 0.2 and abs(_wrap(a[k] + m[k])) <= 0.2
    for k in ("closing_mps", "speed_mps"):
        assert a[k] == pytest.approx(b[k], abs=2e-3) and a[k] == pytest.approx(m[k], abs=2e-3)
    if abs(abs(bearing) - 45.0) > 0.2 and abs(abs(bearing) - 135.0) > 0.2:
        assert a["sector"] == b["sector"] == m["sector"]
