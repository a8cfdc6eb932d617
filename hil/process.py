"""One lifecycle object per subprocess: start, readiness (done by the caller's probe), its own
log file, terminate -> wait -> kill of its whole process group, cleanup at interpreter exit.

The process is started in a new session, so signals reach everything it spawned and nothing
is left orphaned when the harness stops it.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import subprocess
import time
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

from hil.errors import StackProcessError


def _group_members(pgid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid:
                out.append(int(d))
    return out


def _is_zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except OSError:
        return True


_LIVE: weakref.WeakSet[ManagedProcess] = weakref.WeakSet()


def stop_all(timeout_s: float = 1.0) -> None:
    """Stop every process started here and not stopped yet: at interpreter exit, and when a
    campaign worker is told to stop (its stack is in a session of its own: no signal sent to the
    worker reaches it)."""
    for proc in list(_LIVE):
        with contextlib.suppress(Exception):  # one that does not stop must not spare the others
            proc.stop(timeout_s=timeout_s)


atexit.register(stop_all)


class ManagedProcess:
    """A subprocess with a log file and a guaranteed stop."""

    def __init__(
        self,
        argv: Sequence[str],
        log_path: Path,
        *,
        name: str = "stack",
        env: Mapping[str, str] | None = None,
        cwd: Path | None = None,
    ) -> None:
        if not argv:
            raise StackProcessError(f"{name}: empty command line")
        self.argv = list(argv)
        self.log_path = log_path
        self.name = name
        self.env = dict(os.environ if env is None else env)
        self.cwd = cwd
        self._popen: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None

    @property
    def pid(self) -> int | None:
        return None if self._popen is None else self._popen.pid

    def start(self) -> None:
        if self._popen is not None:
            raise StackProcessError(f"{self.name}: already started")
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")  # noqa: SIM115 (closed in stop())
        self._log.write(("$ " + " ".join(self.argv) + "\n").encode())
        self._log.flush()
        try:
            self._popen = subprocess.Popen(
                self.argv,
                stdin=subprocess.DEVNULL,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                env=self.env,
                cwd=self.cwd,
                start_new_session=True,
            )
        except OSError as exc:
            self._log.close()
            self._log = None
            raise StackProcessError(f"{self.name}: cannot start {self.argv[0]!r}: {exc}") from exc
        _LIVE.add(self)

    def alive(self) -> bool:
        return self._popen is not None and self._popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return None if self._popen is None else self._popen.poll()

    def wait(self, timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` (wall) for a natural exit; the return code or None."""
        if self._popen is None:
            return None
        try:
            return self._popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def _signal_group(self, sig: signal.Signals) -> None:
        assert self._popen is not None
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self._popen.pid, sig)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM the process group, wait, then SIGKILL; returns the exit code. Idempotent."""
        if self._popen is None:
            return None
        if self._popen.poll() is None:
            self._signal_group(signal.SIGTERM)
            try:
                self._popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self._signal_group(signal.SIGKILL)
                self._popen.wait(timeout=5.0)
        # children that outlived the leader: kill them and wait until the group is empty
        self._signal_group(signal.SIGKILL)
        self._wait_group_gone(2.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        _LIVE.discard(self)
        return self._popen.returncode

    def _wait_group_gone(self, timeout_s: float) -> None:
        assert self._popen is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                os.killpg(self._popen.pid, 0)
            except (ProcessLookupError, PermissionError):
                return
            if all(_is_zombie(pid) for pid in _group_members(self._popen.pid)):
                return
            time.sleep(0.005)

    def kill_now(self) -> None:
        """SIGKILL at once (fault injection: the stack dies mid-flight)."""
        if self.alive():
            self._signal_group(signal.SIGKILL)
            assert self._popen is not None
            self._popen.wait(timeout=5.0)

    def pause(self) -> None:
        """SIGSTOP (fault injection: the stack hangs)."""
        if self.alive():
            self._signal_group(signal.SIGSTOP)

    def __enter__(self) -> ManagedProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
