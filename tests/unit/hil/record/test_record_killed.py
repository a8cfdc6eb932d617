"""A flight whose harness is SIGKILLed mid-write still leaves a readable record."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hil_record_flightgen import DT_NS, FRAME_EVERY, image, state
from rosbags.highlevel import AnyReader

from hil.record import RecordError, iter_camera_frames, load_record, recover_bag, resolve_bag
from hil.record.salvage import complete_prefix

HERE = Path(__file__).parent
CHILD = """
import sys
sys.path.insert(0, {here!r})
from hil.record import FlightRecorder
from hil_record_flightgen import write_step
rec = FlightRecorder({out!r}, images=True, depth=True, flush_interval_ns=500_000_000)
k = 0
while True:  # writes until killed
    write_step(rec, k)
    k += 1
"""
MIN_STATES = 400  # 8 s of sim time: several chunk flushes before the kill


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("killed") / "rec"
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(here=str(HERE), out=str(out))])
    side = out / "flight.jsonl"
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            if side.exists() and side.read_bytes().count(b'"k":"state"') >= MIN_STATES:
                break
            if proc.poll() is not None:
                pytest.fail(f"writer exited early with {proc.returncode}")
            time.sleep(0.02)
        else:
            pytest.fail("writer did not reach the kill point in 60 s")
        os.kill(proc.pid, signal.SIGKILL)  # mid-way: the writer is busy in its loop
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    return out


def test_killed_bag_is_torn(killed: Path) -> None:
    assert not (killed / "bag" / "metadata.yaml").exists()
    data = next((killed / "bag").glob("*.mcap")).read_bytes()
    assert complete_prefix(data) > 1000  # whole chunks made it to disk


def test_resolve_bag_refuses_a_torn_bag_without_recover(killed: Path, tmp_path: Path) -> None:
    import shutil

    shutil.copytree(killed / "bag", tmp_path / "rec" / "bag")
    with pytest.raises(RecordError, match="never closed"):
        resolve_bag(tmp_path / "rec", recover=False)
    assert resolve_bag(tmp_path / "rec") == tmp_path / "rec" / "bag_recovered"


def test_load_record_of_killed_flight_has_everything_up_to_the_end(killed: Path) -> None:
    r = load_record(killed)
    assert r.source == "jsonl" and not r.complete
    n = len(r.t_ns)
    assert n >= MIN_STATES
    assert np.array_equal(r.t_ns, np.arange(n) * DT_NS)  # a prefix, nothing lost in between
    np.testing.assert_array_equal(r.truth_position_enu[n - 1], state(n - 1)["truth_position_enu"])
    assert r.collisions and r.collisions[0].other == "tree_3"
    assert len(r.frames) >= (n - 1) // FRAME_EVERY


def test_torn_bag_salvage_gives_a_prefix_of_the_frames(killed: Path) -> None:
    r = load_record(killed)
    frames = list(iter_camera_frames(killed / "bag"))
    # at most ~1 flush interval (0.5 s = 7 frame sets) plus one chunk lost at the tail
    assert len(frames) >= len(r.frames) - 12
    assert [f[0] for f in frames] == list(range(len(frames)))
    for seq, _cap, rgb, _dep in frames[-3:]:
        assert np.array_equal(rgb[0], image(seq, 0))
    salvaged = load_record(killed / "bag" / "bag.mcap", prefer="bag")
    assert salvaged.source == "salvaged-bag"
    m = len(salvaged.t_ns)
    assert m >= MIN_STATES - 50 and np.array_equal(salvaged.t_ns, r.t_ns[:m])
    np.testing.assert_allclose(salvaged.truth_velocity_enu, r.truth_velocity_enu[:m], atol=1e-12)


def test_torn_last_sidecar_line_is_ignored_but_a_torn_middle_is_an_error(killed: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "rec"
    shutil.copytree(killed, copy)
    side = copy / "flight.jsonl"
    n = len(load_record(copy).t_ns)
    with side.open("a") as f:
        f.write('{"k":"state","t":12')  # killed in the middle of a line
    assert len(load_record(copy).t_ns) == n
    lines = side.read_text().split("\n")
    lines[5] = lines[5][:10]
    side.write_text("\n".join(lines))
    with pytest.raises(RecordError, match="flight.jsonl:6: not JSON"):
        load_record(copy)


def test_recover_bag_writes_a_complete_rosbag2(killed: Path) -> None:
    dst = recover_bag(killed / "bag")
    assert dst == killed / "bag_recovered" and (dst / "metadata.yaml").exists()
    with AnyReader([dst]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert topics["/odom/truth"] >= MIN_STATES - 50
    assert topics["/camera/left/image_raw"] == len(list(iter_camera_frames(killed / "bag")))
    assert recover_bag(dst) == dst  # already complete
    assert resolve_bag(killed) == dst  # the recovered bag is found again
    with pytest.raises(RecordError, match="exists already"):
        recover_bag(killed / "bag")
