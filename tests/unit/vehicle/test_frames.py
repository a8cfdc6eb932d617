import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from vehicle import frames

finite = st.floats(-1e3, 1e3, allow_nan=False)


def test_enu_north_is_ned_x():
    assert np.allclose(frames.enu_to_ned([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])
    assert np.allclose(frames.enu_to_ned([0.0, 0.0, 2.0]), [0.0, 0.0, -2.0])


@given(st.tuples(finite, finite, finite))
def test_enu_ned_round_trip(v):
    assert np.allclose(frames.ned_to_enu(frames.enu_to_ned(v)), v)


@given(st.floats(-math.pi, math.pi))
def test_yaw_round_trip(yaw):
    back = frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw))
    assert abs(frames.wrap_pi(back - yaw)) < 1e-9


def test_facing_north_is_ned_yaw_zero():
    # ENU yaw pi/2 (nose to north) is NED heading 0.
    assert abs(frames.yaw_enu_to_ned(math.pi / 2)) < 1e-12
    # level body facing east: NED attitude = yaw +90 deg.
    q = frames.attitude_flu_enu_to_frd_ned([0, 0, 0, 1])
    r = frames.quat_xyzw_to_matrix(q)
    roll, pitch, yaw = frames.matrix_to_euler_rpy(r)
    assert abs(roll) < 1e-9 and abs(pitch) < 1e-9 and abs(yaw - math.pi / 2) < 1e-9


@given(st.tuples(finite, finite, finite, finite).filter(lambda q: np.linalg.norm(q) > 1e-3))
def test_quat_matrix_round_trip(q):
    qn = np.asarray(q) / np.linalg.norm(q)
    back = frames.matrix_to_quat_xyzw(frames.quat_xyzw_to_matrix(qn))
    assert np.allclose(np.abs(np.dot(back, qn)), 1.0, atol=1e-9)
    q2 = frames.attitude_frd_ned_to_flu_enu(frames.attitude_flu_enu_to_frd_ned(qn))
    assert np.allclose(np.abs(np.dot(q2, qn)), 1.0, atol=1e-9)
