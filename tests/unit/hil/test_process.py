import sys
import time

import psutil

from hil.process import ManagedProcess


def test_terminate_wait_kill_leaves_no_orphan(tmp_path):
    # A parent that spawns a child that ignores SIGTERM: both must be gone after stop().
    code = (
        "import signal, subprocess, sys, time;"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN);"
        "subprocess.Popen([sys.executable, '-c', 'import signal,time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)']);"
        "print('ready', flush=True); time.sleep(60)"
    )
    proc = ManagedProcess([sys.executable, "-c", code], tmp_path / "p.log", name="t")
    proc.start()
    deadline = time.monotonic() + 10
    while b"\nready" not in (tmp_path / "p.log").read_bytes():
        assert time.monotonic() < deadline
        time.sleep(0.01)
    parent = psutil.Process(proc.pid)
    kids = parent.children(recursive=True)
    assert kids
    proc.stop(timeout_s=0.3)
    assert not proc.alive()
    for k in kids:
        assert not k.is_running() or k.status() == psutil.STATUS_ZOMBIE
    assert "$ " in (tmp_path / "p.log").read_text()


def test_natural_exit_code(tmp_path):
    proc = ManagedProcess([sys.executable, "-c", "raise SystemExit(3)"], tmp_path / "p.log")
    proc.start()
    assert proc.wait(10) == 3
    assert proc.stop() == 3
