import numpy as np

from hil.faults import CameraFaultInjector
from hil.frames_server import CAM_LEFT, CAM_RIGHT, ENC_RGB8, Image
from hil.scenario import Fault

MS = 1_000_000


def _set(t_ns):
    val = (t_ns // MS) % 251
    return [
        Image(CAM_LEFT, ENC_RGB8, np.full((2, 3, 3), val, np.uint8)),
        Image(CAM_RIGHT, ENC_RGB8, np.full((2, 3, 3), 255 - val, np.uint8)),
    ]


def _run(faults, times, seed=0):
    inj = CameraFaultInjector(faults, seed)
    return [inj.apply(t, _set(t)) for t in times]


TIMES = [k * 100 * MS for k in range(20)]


def test_off_removes_only_that_camera_for_its_window():
    out = _run([Fault(at_s=0.5, duration_s=0.5, target="left", kind="off")], TIMES)
    cams = [[i.camera_id for i in s] for s in out]
    assert cams[4] == [0, 1] and cams[5] == [1] and cams[9] == [1] and cams[10] == [0, 1]


def test_stuck_repeats_last_good_content():
    out = _run([Fault(at_s=0.5, target="right", kind="stuck")], TIMES)
    frozen = out[4][1].data
    for s in out[5:]:
        assert np.array_equal(s[1].data, frozen)
        assert s[1].capture_time_ns is None  # new capture time, old content
    assert not np.array_equal(out[6][0].data, out[5][0].data)  # left unaffected


def test_delayed_sends_older_capture_with_its_time():
    out = _run([Fault(at_s=1.0, target="left", kind="delayed", delay_ms=300)], TIMES)
    img = out[15][0]
    assert img.capture_time_ns == 1200 * MS
    assert np.array_equal(img.data, _set(1200 * MS)[0].data)


def test_desync_skews_header_time():
    out = _run([Fault(at_s=0.0, target="right", kind="desync", skew_ms=40)], TIMES[:3])
    assert out[2][1].capture_time_ns == 240 * MS and out[2][0].capture_time_ns is None


def test_intermittent_is_seeded_and_near_rate():
    f = [Fault(at_s=0.0, target="both", kind="intermittent", drop_rate=0.3)]
    times = [k * 10 * MS for k in range(2000)]
    a = _run(f, times, seed=5)
    b = _run(f, times, seed=5)
    assert [len(s) for s in a] == [len(s) for s in b]
    kept = sum(len(s) for s in a) / (2 * len(times))
    assert 0.65 < kept < 0.75


def test_garbage_black_and_mavlink_injection_and_clear():
    inj = CameraFaultInjector([], seed=1)
    assert inj.inject(0, 202, 3, 0.0)  # both cameras garbage
    s = inj.apply(100 * MS, _set(100 * MS))
    assert len(s) == 2 and s[0].data.std() > 10
    assert inj.inject(200 * MS, 202, 0, 0.0)  # OK clears
    s = inj.apply(300 * MS, _set(300 * MS))
    assert np.array_equal(s[0].data, _set(300 * MS)[0].data)
    assert not inj.inject(0, 4, 1, 0.0)  # GPS is not a camera unit
