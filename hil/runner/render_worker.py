"""Frame sets rendered in a second process, while the harness steps the physics on (lockstep).

Rendering is most of the harness's work per frame (TinyRenderer: ≈ 7 ms per 160x120 camera,
≈ 25 ms per 320x240 camera on this project's 2-core machine; docs/benchmarks.md), and in lockstep
it sat on the critical path: the harness stepped the physics to the capture time, rendered both
cameras, and only then sent the frame set and stepped on. :class:`RenderWorker` is a subprocess
(:func:`main` in a fresh interpreter) that builds its own copy of the flight's simulation (the
same world object, vehicle and rig configuration, the same seed) and renders both cameras from the
pose it is sent. The runner (hil/runner/flight.py) asks it for frame set k at capture time,
steps the physics on toward the next capture, and sends frame set k to the stack as soon as the
worker has it, with the autopilot's telemetry held up to the tick the send came due at (not
later); the gate of frame set k waits for it. The stack sees the same frames and the same
telemetry, and its answers apply at the same sim times: the same flight.

Same images, byte for byte: TinyRenderer's image is a function of the scene's poses *and of what
the same PyBullet client rendered before* (measured: rendering only the right camera in the
worker and the left in the harness changed single edge pixels, and a 320x240 flight diverged
after 11 s). So the worker renders both cameras, left then right, every frame set, as the
harness does without it; it sets the vehicle's pose and every moving obstacle's position at the
capture time exactly as the flight's simulation has them, and renders with the same view matrix
(the harness sends the body's rotation matrix itself). tests/integration/test_render_worker.py
checks the images on every rig preset, and whole flights (trajectory digest and every recorded
image) at 160x120 with oracle depth and moving obstacles and at 320x240 with the CNN.

If the worker fails (it cannot start, dies, or sends nothing within its wall-clock limit), the
flight renders in the harness from then on and records why in its events; a frame set the worker
was rendering is lost (the vehicle has moved on since its capture), so that flight is no longer
the serial flight from there.

The protocol on the worker's stdin and stdout: length-prefixed pickles (8 bytes, little-endian
length). First the set-up ``(sim_config_dict, world, seed)``, answered by ``("ready", None)`` or
``("error", text)``; then one request ``(time_ns, position_enu, quat_xyzw, R_enu_flu,
want_depth)`` per frame set, answered by ``("image", (left_rgb, left_depth, right_rgb,
right_depth))`` (depths None when not wanted) or ``("error", text)``; an empty request (or end
of input) ends the worker. Only this module writes and reads it, both ends.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

from hil.errors import HilError

HEADER = struct.Struct("<Q")
#: the worker's set-up (imports, the PyBullet scene) may take this long on a loaded machine
READY_TIMEOUT_S = 60.0
#: one frame set's render; the harness falls back to its own render after this
FRAME_TIMEOUT_S = 30.0


class RenderWorkerError(HilError):
    """The render worker could not start, died, or did not answer in time."""


def _write(stream: IO[bytes], obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes:
    """``n`` bytes from ``fd``, waiting until ``deadline`` (monotonic; None: no limit)."""
    chunks: list[bytes] = []
    left = n
    while left:
        if deadline is not None:
            wait = deadline - time.monotonic()
            if wait <= 0 or not select.select([fd], [], [], wait)[0]:
                raise TimeoutError(f"no answer within the time limit ({n - left} of {n} bytes)")
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            raise EOFError(f"the stream ended ({n - left} of {n} bytes)")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _read(fd: int, deadline: float | None) -> Any:
    (length,) = HEADER.unpack(_read_exact(fd, HEADER.size, deadline))
    if length == 0:
        return None
    return pickle.loads(_read_exact(fd, length, deadline))


class RenderWorker:
    """A subprocess that renders the flight's cameras; see the module docstring.

    ``start`` returns at once (the worker builds its scene while the harness starts the stack);
    ``wait_ready`` waits for it. Per frame set: ``request(sim)`` at its capture, ``ready()`` to
    poll, ``result()`` to take it (one request at a time)."""

    def __init__(self, proc: subprocess.Popen[bytes], log_path: Path | None) -> None:
        self._proc = proc
        self.log_path = log_path
        self._ready = False
        self._pending = False

    @classmethod
    def start(cls, sim_config: Any, world: Any, seed: int, log_path: Path | None = None) -> RenderWorker:
        log: IO[bytes] | int = subprocess.DEVNULL
        if log_path is not None:
            log = open(log_path, "wb")  # noqa: SIM115 - handed to the child, closed below
        try:
            proc = subprocess.Popen(
                # not ``-m hil.runner.render_worker``: the package imports this module first,
                # and runpy would then run a second copy of it
                [sys.executable, "-c", "import sys; from hil.runner.render_worker import main; sys.exit(main())"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, close_fds=True,
            )
        except OSError as exc:
            raise RenderWorkerError(f"cannot start the render worker: {exc}") from exc
        finally:
            if not isinstance(log, int):
                log.close()
        worker = cls(proc, log_path)
        try:
            assert proc.stdin is not None
            _write(proc.stdin, (sim_config.model_dump(), world, int(seed)))
        except (OSError, pickle.PicklingError) as exc:
            worker.close()
            raise RenderWorkerError(f"cannot send the render worker its scene: {exc}") from exc
        return worker

    def _why_gone(self) -> str:
        code = self._proc.poll()
        where = f"; its output: {self.log_path}" if self.log_path is not None else ""
        return (f"exit code {code}" if code is not None else "still running") + where

    def _answer(self, timeout_s: float) -> Any:
        assert self._proc.stdout is not None
        try:
            msg = _read(self._proc.stdout.fileno(), time.monotonic() + timeout_s)
        except (TimeoutError, EOFError, OSError, pickle.UnpicklingError) as exc:
            raise RenderWorkerError(f"render worker: {exc} ({self._why_gone()})") from exc
        if not isinstance(msg, tuple) or len(msg) != 2:
            raise RenderWorkerError(f"render worker: unexpected answer {type(msg).__name__}")
        kind, body = msg
        if kind == "error":
            raise RenderWorkerError(f"render worker: {body}")
        return kind, body

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        if self._ready:
            return
        kind, _ = self._answer(timeout_s)
        if kind != "ready":
            raise RenderWorkerError(f"render worker: expected ready, got {kind!r}")
        self._ready = True

    def request(self, sim: Any, depth: bool = True) -> None:
        """Ask for both cameras at the simulation's present time and vehicle pose (without
        their depth images when ``depth`` is False: less to copy)."""
        self.wait_ready()
        pos, rot = sim.body_pose()
        quat = sim.true_state().quat_xyzw
        assert self._proc.stdin is not None
        try:
            _write(self._proc.stdin, (int(sim.time_ns), pos, quat, rot, bool(depth)))
        except OSError as exc:
            raise RenderWorkerError(f"render worker: cannot send a request: {exc} ({self._why_gone()})") from exc
        self._pending = True

    def ready(self) -> bool:
        """Whether the answer to the last request can be read without waiting."""
        assert self._proc.stdout is not None
        return bool(select.select([self._proc.stdout.fileno()], [], [], 0.0)[0])

    def result(self, timeout_s: float = FRAME_TIMEOUT_S) -> tuple[Any, Any, Any, Any]:
        """The left rgb (H x W x 3 uint8), left z-depth (H x W float32; None when not asked
        for), right rgb and right z-depth of the last request."""
        if not self._pending:
            raise RenderWorkerError("render worker: result() without a request")
        self._pending = False
        kind, body = self._answer(timeout_s)
        if kind != "image":
            raise RenderWorkerError(f"render worker: expected an image, got {kind!r}")
        l_rgb, l_depth, r_rgb, r_depth = body
        return l_rgb, l_depth, r_rgb, r_depth

    def close(self, timeout_s: float = 2.0) -> None:
        """End the worker (an empty request), then terminate it if it does not exit."""
        proc = self._proc
        if self._pending and proc.poll() is None:  # read its last answer, or it blocks writing it
            with contextlib.suppress(RenderWorkerError):
                self.result(timeout_s)
        with contextlib.suppress(OSError, ValueError):
            if proc.stdin is not None and not proc.stdin.closed:
                proc.stdin.write(HEADER.pack(0))
                proc.stdin.close()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        with contextlib.suppress(OSError, ValueError):
            if proc.stdout is not None:
                proc.stdout.close()


def serve(stdin: IO[bytes], stdout: IO[bytes]) -> int:
    """The worker's side: build the scene, then render both cameras per request until told to end."""
    import pybullet as p

    from vehicle.rig import StaticPose
    from vehicle.sim import SimConfig, Simulation

    fd = stdin.fileno()
    try:
        setup = _read(fd, None)
    except (EOFError, OSError, pickle.UnpicklingError) as exc:
        print(f"render worker: no set-up: {exc}", file=sys.stderr)
        return 2
    if setup is None:
        return 0
    try:
        cfg_dict, world, seed = setup
        sim = Simulation(SimConfig.model_validate(cfg_dict), world, seed=seed)
    except Exception as exc:  # the set-up is the harness's; say what failed and stop
        _write(stdout, ("error", f"cannot build the scene: {type(exc).__name__}: {exc}"))
        return 1
    cid, quad = sim.client_id, sim.quad.body_id
    moving = [(sim.scene.obstacle_ids[i], world.obstacles[i]) for i in world.moving_obstacles]
    _write(stdout, ("ready", None))
    try:
        while True:
            try:
                req = _read(fd, None)
            except EOFError:
                break
            if req is None:
                break
            t_ns, pos, quat, rot, want_depth = req
            try:
                for bid, obs in moving:  # as Simulation.step places them at the new time
                    p.resetBasePositionAndOrientation(bid, obs.position_at(t_ns).tolist(), [0, 0, 0, 1],
                                                      physicsClientId=cid)
                p.resetBasePositionAndOrientation(quad, [float(v) for v in pos], [float(v) for v in quat],
                                                  physicsClientId=cid)
                frame = sim.rig.render(StaticPose(cid, np.asarray(pos), np.asarray(rot), int(t_ns)))
            except Exception as exc:
                _write(stdout, ("error", f"render failed: {type(exc).__name__}: {exc}"))
                continue
            if want_depth:
                _write(stdout, ("image", (frame.left.rgb, frame.left.depth, frame.right.rgb, frame.right.depth)))
            else:
                _write(stdout, ("image", (frame.left.rgb, None, frame.right.rgb, None)))
    except (BrokenPipeError, OSError):
        return 0  # the harness went away
    finally:
        sim.close()
    return 0


def main() -> int:
    # The protocol gets its own copy of stdout; fd 1 goes to stderr, because PyBullet prints its
    # build time on stdout when it is imported (and C code may print more).
    proto = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    return serve(sys.stdin.buffer, proto)


if __name__ == "__main__":
    sys.exit(main())
