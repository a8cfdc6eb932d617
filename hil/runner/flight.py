"""One closed-loop flight: simulation + autopilot here, the avoidance stack as a subprocess.

Lockstep (docs/interfaces.md): frame k is captured at ``t_k``; sim time never passes
``t_k + latency`` until the stack has acked frame k (and, when it says *answered*, its setpoint
has arrived). Messages from the stack are applied only at those gates, at the gate's sim time,
so the trajectory is a function of the seed alone. Frame k+1 is rendered *before* the runner
waits for the ack of frame k, so rendering overlaps the stack's work. With a render worker
(``FlightOptions.parallel_render``, hil/runner/render_worker.py) frame k+1 is rendered in a
second process while the physics steps on, and sent as soon as it is there with the telemetry
held up to the tick its send came due at: the same flight, with the rendering off the harness's
critical path.

The only wall-clock limits of the whole product live here: the stack's start-up and a
per-frame watchdog that catches a hung stack.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import shlex
import shutil
import socket
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.errors import (
    FlightSetupError,
    FrameTransportError,
    HilError,
    LockstepTimeout,
    StackProcessError,
)
from hil.faults import CAMERA_UNITS, STACK_HANG, STACK_KILL, UNIT_AVOIDANCE, CameraFaultInjector
from hil.frames_server import CAM_LEFT, CAM_RIGHT, ENC_DEPTH32F, ENC_RGB8, FrameServer, Image
from hil.process import ManagedProcess
from hil.runner.render_worker import RenderWorker, RenderWorkerError
from hil.runner.stack_link import named_value, stack_argv, wait_for_setpoint
from hil.scenario import Scenario
from vehicle import frames
from vehicle.errors import VehicleError

RECORD_RATE_HZ = 50.0
#: The harness has no RC. Without RC, PX4's offboard-loss fallback of COM_OBL_RC_ACT's manual
#: actions ends in Hold (the emulator follows that chain); a flight test wants the vehicle down,
#: so the harness sets the action to Land (4) explicitly, as a PX4 user would.
HARNESS_AUTOPILOT_PARAMS: dict[str, float] = {"COM_OBL_RC_ACT": 4.0}
END_AFTER_LANDED_S = 1.0
AFTER_STACK_EXIT_S = 30.0


@dataclass
class FlightOptions:
    """How to fly a scenario, beyond the scenario itself: where the report goes, the seed (None:
    the scenario's), the stack's command line and mono source (None: the scenario's), lockstep
    or real time, the runner's wall-clock watchdogs (the only wall-clock limits), what to
    record, and when to stop. Options never change the world or the vehicle."""

    out_dir: Path
    seed: int | None = None
    stack_command: list[str] | None = None
    mono: str | None = None
    realtime: bool = False
    speed: float = 1.0
    frame_timeout_s: float = 30.0
    startup_timeout_s: float = 90.0
    record_images: bool | None = None
    record_bag: bool = True
    duration_s: float | None = None
    #: end the flight this long (sim s) after the goal is reached, instead of flying on until
    #: landed: a campaign's outcome (reached, no collision on the way) is decided by then.
    #: None (``hil fly``, acceptance) flies the whole mission, landing included.
    end_after_goal_s: float | None = None
    progress: Callable[[float], None] | None = None
    extra_stack_args: list[str] = field(default_factory=list)
    #: lockstep: render each frame set in a second process while this one steps the physics on
    #: (hil/runner/render_worker.py): the same flight, byte for byte; worth it when a core is
    #: free for it (one flight at a time), not when concurrent flights already fill the cores.
    parallel_render: bool = False


@dataclass
class FlightResult:
    """What one flight left: its summary, report folder, record and world. The verdict against
    a scenario's pass criteria is ``hil.checks.judge(scenario, record, summary)``."""

    summary: dict[str, Any]
    out_dir: Path
    record: Any = None
    world: Any = None


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


REPORT_MARKERS = ("flight.jsonl", "summary.json", "flight.tlog")


def _clear_previous_report(out: Path) -> None:
    """A re-run into the same folder replaces the earlier flight's report (only a folder that
    holds a report is cleared; anything else there is refused rather than deleted)."""
    if not out.exists():
        return
    if not out.is_dir():
        raise HilError(f"report folder {out} exists and is not a folder")
    entries = list(out.iterdir())
    if not entries:
        return
    if not any((out / m).exists() for m in REPORT_MARKERS):
        raise HilError(f"report folder {out} is not empty and holds no earlier flight report; choose another --out")
    shutil.rmtree(out)


def default_stack_command() -> list[str]:
    return [sys.executable, "-m", "avoidance"]


class _TrajectoryDigest:
    """sha256 over the true state at every recorded sample: equal digests = identical flights."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()

    def add(self, t_ns: int, pos: np.ndarray, vel: np.ndarray, quat: np.ndarray) -> None:
        self._h.update(np.int64(t_ns).tobytes())
        self._h.update(np.concatenate([pos, vel, quat]).astype(np.float64).tobytes())

    def hexdigest(self) -> str:
        return self._h.hexdigest()


@dataclass
class _Tally:
    """What a flight counts as it goes; its summary is made of these (a flight that could not be
    set up has an empty tally)."""

    events: list[tuple[int, str, str]] = field(default_factory=list)
    stack_values: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    commands: int = 0
    frames_sent: int = 0
    frames_skipped: int = 0
    frames_dropped: int = 0
    answered: int = 0
    collisions: list[tuple[int, list[float], str]] = field(default_factory=list)
    goal_time_ns: int | None = None
    stack_exit_code: int | None = None
    sim_end_ns: int = 0
    digest: _TrajectoryDigest = field(default_factory=_TrajectoryDigest)


def _summary(
    sc: Scenario,
    seed: int,
    tally: _Tally,
    *,
    wall_s: float,
    error: str | None,
    stack_argv: list[str] | None = None,
    start_enu: np.ndarray | None = None,
    goal_enu: np.ndarray | None = None,
) -> dict[str, Any]:
    """The flight's summary (the same keys whether or not the flight could be set up)."""
    sim_s = tally.sim_end_ns / 1e9
    lat = [v for _t, v in tally.stack_values.get("lat_ms", [])]
    return {
        "scenario": sc.name,
        "seed": seed,
        "stack_command": shlex.join(stack_argv or []),
        "success": bool(tally.goal_time_ns is not None and not tally.collisions and error is None),
        "collision": bool(tally.collisions),
        "collisions": len(tally.collisions),
        "goal_reached": tally.goal_time_ns is not None,
        "time_to_goal_s": None if tally.goal_time_ns is None else tally.goal_time_ns / 1e9,
        "sim_time_s": sim_s,
        "wall_time_s": wall_s,
        "real_time_factor": sim_s / wall_s if wall_s > 0 else math.nan,
        "frames_sent": tally.frames_sent,
        "frames_answered": tally.answered,
        "frames_skipped": tally.frames_skipped,
        "frames_dropped": tally.frames_dropped,
        "setpoints": tally.commands,
        "stack_latency_p50_ms": float(np.percentile(lat, 50)) if lat else None,
        "stack_latency_p95_ms": float(np.percentile(lat, 95)) if lat else None,
        "stack_exit_code": tally.stack_exit_code,
        "trajectory_digest": tally.digest.hexdigest(),
        "start_enu": [] if start_enu is None else [float(x) for x in start_enu],
        "goal_enu": [] if goal_enu is None else [float(x) for x in goal_enu],
        "goal_radius_m": sc.goal_radius_m,
        "error": error,
    }


@dataclass
class _LoopState:
    """The main loop's bookkeeping between ticks."""

    duration_ns: int
    rec_every: int  # physics ticks per recorded sample
    next_capture: int  # sim ns of the next frame capture
    wall0: float  # wall clock at the start (real-time pacing)
    lockstep: bool
    seq: int = 0
    tick: int = 0
    ready: deque[tuple[int, int, list[Image]] | _WorkerFrame] = field(default_factory=deque)  # rendered, not sent
    outstanding: deque[tuple[int, int, int]] = field(default_factory=deque)  # (seq, capture_ns, gate_ns)
    landed_since: int | None = None
    stack_gone_at: int | None = None
    was_armed: bool = False
    worker_frame: _WorkerFrame | None = None  # requested from the render worker, not collected
    due: _WorkerFrame | None = None  # its send is due (lockstep), waiting for the worker's images


@dataclass
class _WorkerFrame:
    """A frame set the render worker renders: delivered images once collected, and the number
    of telemetry datagrams held when its send came due."""

    seq: int
    capture_ns: int
    imgs: list[Image] | None = None
    mark: int = 0


class Flight:
    """Owns every resource of one flight (world, simulation, autopilot, frame server, stack
    process, recorder). Construction builds all of them or, failing, releases what it had
    opened and raises :class:`FlightSetupError`; ``run()`` flies once and always releases them.
    """

    def __init__(self, scenario: Scenario, options: FlightOptions) -> None:
        from hil.autopilot import Autopilot, AutopilotConfig, LinkConfig
        from hil.record import FlightRecorder
        from hil.scenario import world_spec
        from vehicle.sim import SimConfig, Simulation
        from vehicle.worlds import generate_world

        self._wall0 = time.monotonic()
        self.sc = scenario
        self.opt = options
        self.seed = scenario.seed if options.seed is None else options.seed
        self.out = options.out_dir
        _clear_previous_report(self.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.tally = _Tally()
        self.mono = options.mono or scenario.stack.mono
        self._setpoint_ms_seen: set[int] = set()
        self._ap_events_seen = 0
        self._recorder: FlightRecorder | None = None
        self._render_worker: RenderWorker | None = None
        sc = scenario
        with contextlib.ExitStack() as undo:  # releases what was opened if a later step fails
            try:
                self.world = generate_world(world_spec(sc.world), seed=self.seed)
                sim_config = SimConfig.model_validate({"quad": sc.quad, "rig": sc.rig.sim_config()})
                self.sim = undo.enter_context(Simulation(sim_config, self.world, seed=self.seed))
                if options.parallel_render and sc.mode == "lockstep" and not options.realtime:
                    # it builds its scene while the stack starts
                    self._render_worker = RenderWorker.start(sim_config, self.world, self.seed,
                                                             log_path=self.out / "render_worker.log")
                    undo.callback(self._close_render_worker)
                self.stack_port = free_udp_port()
                self.ap = Autopilot(
                    self.sim,
                    AutopilotConfig(
                        links=[LinkConfig(name="offboard", remote_port=self.stack_port, local_port=0)],
                        tlog_path=self.out / "flight.tlog",
                        params={**HARNESS_AUTOPILOT_PARAMS, **sc.autopilot_params},
                    ),
                    seed=self.seed,
                )
                undo.callback(self.ap.close)
                self.faults = CameraFaultInjector(sc.faults, self.seed, on_event=self._event)
                for unit in (*CAMERA_UNITS, UNIT_AVOIDANCE):
                    self.ap.register_failure_unit(unit, self._on_inject_failure)
                self.calibration_path = self.out / "rig.yaml"
                self.sim.rig.calibration.to_yaml(self.calibration_path)
                self.server = undo.enter_context(FrameServer())
                self.start_enu = np.array(self.world.start_enu_m, dtype=np.float64)
                self.goal_enu = np.array(self.world.goal_enu_m, dtype=np.float64)
                self.stack_argv = stack_argv(
                    options.stack_command or sc.stack.command or default_stack_command(),
                    mavlink_port=self.stack_port,
                    camera_url=self.server.url,
                    calibration=str(self.calibration_path),
                    goal_ned=[float(x) for x in frames.enu_to_ned(self.goal_enu - self.start_enu)],
                    mono=self.mono,
                    seed=self.seed,
                    altitude_m=sc.flight_altitude_m,
                    config=sc.stack.config,
                    baseline="straight" if sc.stack.kind == "straight" else None,
                    extra=[*sc.stack.extra_args, *options.extra_stack_args],
                )
                self.stack = ManagedProcess(self.stack_argv, self.out / "stack.log", name="stack")  # not started
                if options.record_bag:
                    images = sc.record_images if options.record_images is None else options.record_images
                    self._recorder = undo.enter_context(
                        FlightRecorder(
                            self.out, images=images, depth=images and self._record_depth,
                            estimate_origin_enu=self.start_enu,
                        )
                    )
                    if images:  # the stack's refined depth and weights of every frame, beside the cameras
                        self.server.on_view = self._recorder.add_view
            except (HilError, VehicleError, ValueError, OSError) as exc:
                raise FlightSetupError(f"{sc.name} (seed {self.seed}): cannot set up the flight: {exc}") from exc
            undo.pop_all()  # built: from here on run() owns the release

    @property
    def _record_depth(self) -> bool:
        if self.sc.record_depth is not None:
            return self.sc.record_depth
        return self.mono == "oracle"

    # ---------------------------------------------------------------- events
    def _event(self, t_ns: int, kind: str, text: str) -> None:
        self.tally.events.append((t_ns, kind, text))
        if self._recorder is not None:
            self._recorder.add_event(t_ns, kind, text)

    def _on_inject_failure(self, unit: int, failure_type: int, param3: float) -> bool:
        t = self.sim.time_ns
        if unit == UNIT_AVOIDANCE:
            if failure_type == STACK_KILL:
                self._event(t, "fault", "stack killed (MAV_CMD_INJECT_FAILURE)")
                self.stack.kill_now()
                return True
            if failure_type == STACK_HANG:
                self._event(t, "fault", "stack hung (MAV_CMD_INJECT_FAILURE)")
                self.stack.pause()
                return True
            return False
        return self.faults.inject(t, unit, failure_type, param3)

    # ---------------------------------------------------------------- stack I/O
    def _handle_stack_messages(self, msgs: list[Any]) -> None:
        t = self.sim.time_ns
        for m in msgs:
            mtype = m.get_type()
            if mtype == "SET_POSITION_TARGET_LOCAL_NED":
                self.tally.commands += 1
                self._setpoint_ms_seen.add(int(m.time_boot_ms))
                if self._recorder is not None:
                    self._recorder.add_command(
                        t,
                        int(m.time_boot_ms) * 1_000_000,
                        vx=float(m.vx),
                        vy=float(m.vy),
                        vz=float(m.vz),
                        yaw_rad=float(m.yaw),
                        yaw_rate_radps=float(m.yaw_rate),
                        type_mask=int(m.type_mask),
                        frame=int(m.coordinate_frame),
                    )
            elif mtype == "NAMED_VALUE_FLOAT":
                name, tv, _value = named_value(m)
                self.tally.stack_values.setdefault(name, []).append((tv, float(m.value)))
                if self._recorder is not None:
                    self._recorder.add_stack_value(tv, name, float(m.value))
            elif mtype == "STATUSTEXT":
                text = m.text.decode() if isinstance(m.text, bytes) else str(m.text)
                self._event(t, "stack_statustext", text.rstrip("\x00"))

    def _service_stack(self) -> None:
        # Replies (COMMAND_ACK, PARAM_VALUE, ...) go out at once; telemetry stays held.
        link = self.ap.links["offboard"]
        held = link.hold
        link.hold = False
        try:
            msgs = self.ap.service_links(["offboard"])
        finally:
            link.hold = held
        self._handle_stack_messages(msgs)

    def _close_render_worker(self) -> None:
        if self._render_worker is not None:
            self._render_worker.close()
            self._render_worker = None

    def _drop_render_worker(self, exc: RenderWorkerError, st: _LoopState | None = None) -> None:
        """The worker failed: say so, and render in the harness from now on. A frame set it was
        rendering is lost (the vehicle has moved on since its capture)."""
        lost = st is not None and st.worker_frame is not None
        self._event(self.sim.time_ns, "render_worker",
                    f"{exc}; rendering in the harness from now on"
                    + ("; the frame set it was rendering is lost" if lost else ""))
        self._close_render_worker()
        if st is not None and st.worker_frame is not None:
            wf, st.worker_frame = st.worker_frame, None
            self.tally.frames_dropped += 1
            if st.ready and st.ready[0] is wf:
                st.ready.popleft()
            if st.due is wf:
                st.due = None
                st.outstanding = deque(o for o in st.outstanding if o[0] != wf.seq)

    def _deliver(self, seq: int, capture_ns: int, frame: Any) -> list[Image]:
        """A rendered frame set (a StereoFrame) as the images sent for capture ``capture_ns``:
        the scenario's camera faults applied, recorded."""
        want_depth = self.mono == "oracle"
        imgs = [Image(CAM_LEFT, ENC_RGB8, frame.left.rgb), Image(CAM_RIGHT, ENC_RGB8, frame.right.rgb)]
        if want_depth:
            imgs += [
                Image(CAM_LEFT, ENC_DEPTH32F, frame.left.depth),
                Image(CAM_RIGHT, ENC_DEPTH32F, frame.right.depth),
            ]
        delivered = self.faults.apply(capture_ns, imgs)
        if self._recorder is not None:
            got = {(i.camera_id, i.encoding): i.data for i in delivered}
            self._recorder.add_images(
                capture_ns,
                seq,
                left_rgb=got.get((CAM_LEFT, ENC_RGB8)),
                right_rgb=got.get((CAM_RIGHT, ENC_RGB8)),
                left_depth=got.get((CAM_LEFT, ENC_DEPTH32F)) if self._record_depth else None,
                right_depth=got.get((CAM_RIGHT, ENC_DEPTH32F)) if self._record_depth else None,
            )
        return delivered

    def _render_frame_set(self, seq: int) -> list[Image]:
        return self._deliver(seq, self.sim.time_ns, self.sim.rig.render(self.sim))

    def _collect(self, st: _LoopState, block: bool) -> bool:
        """The worker's frame set, once it has rendered it (``block``: wait for it): delivered
        as the harness's own render would have been. False when it is not there yet."""
        from vehicle.rig import CAMERA_IDS, CameraImage, StereoFrame

        wf, worker = st.worker_frame, self._render_worker
        if wf is None or worker is None:
            return True
        if not block and not worker.ready():
            return False
        try:
            l_rgb, l_d, r_rgb, r_d = worker.result()
        except RenderWorkerError as exc:
            self._drop_render_worker(exc, st)
            return True
        frame = StereoFrame(wf.capture_ns, CameraImage(CAMERA_IDS["left"], wf.capture_ns, l_rgb, l_d),
                            CameraImage(CAMERA_IDS["right"], wf.capture_ns, r_rgb, r_d))
        wf.imgs = self._deliver(wf.seq, wf.capture_ns, frame)
        st.worker_frame = None
        return True

    def _transmit_due(self, st: _LoopState, block: bool) -> None:
        """Send the frame set whose send was due (lockstep) once the worker has rendered it,
        with the autopilot's telemetry up to the tick it was due at, not later."""
        wf = st.due
        if wf is None:
            return
        if wf.imgs is None and not self._collect(st, block):
            return
        if st.due is not wf or wf.imgs is None:  # lost with a failed worker
            return
        st.due = None
        if not self._send(wf.seq, wf.capture_ns, wf.imgs, telemetry_upto=wf.mark):
            st.outstanding = deque(o for o in st.outstanding if o[0] != wf.seq)

    # ---------------------------------------------------------------- main loop
    def run(self) -> FlightResult:
        """Start the stack, fly until an end rule holds, release everything; the result says
        what happened (a harness error ends the flight and is in its summary)."""
        error: str | None = None
        try:
            self._start_stack()
            self._loop()
        except HilError as exc:
            error = str(exc)
            self.tally.events.append((self.sim.time_ns, "error", error))
        finally:
            wall = time.monotonic() - self._wall0
            self._teardown()
        return self._finish(wall, error)

    def _start_stack(self) -> None:
        """Start the stack and wait for it to connect; a stack that dies or never connects is
        an error that names its exit code and its log."""
        self.stack.start()
        try:
            self.server.wait_for_client(self.opt.startup_timeout_s, alive=self.stack.alive)
        except FrameTransportError as exc:
            raise StackProcessError(
                f"{exc} (exit code {self.stack.returncode}; its output: {self.stack.log_path})"
            ) from exc
        self._event(self.sim.time_ns, "stack_ready", "stack connected to the frame server")
        if self._render_worker is not None:
            try:
                self._render_worker.wait_ready()
            except RenderWorkerError as exc:
                self._drop_render_worker(exc)

    def _loop(self) -> None:
        """Tick the simulation until an end rule holds; each tick: faults on the stack process,
        capture, the frame exchange (lockstep gates or wall-clock pacing), one autopilot step,
        then the ground truth."""
        sim, sc = self.sim, self.sc
        st = _LoopState(
            duration_ns=round((self.opt.duration_s or sc.duration_s) * 1e9),
            rec_every=max(1, round(1e9 / RECORD_RATE_HZ / sim.physics_dt_ns)),
            next_capture=sc.frame_period_ns,
            wall0=time.monotonic(),
            lockstep=sc.mode == "lockstep" and not self.opt.realtime,
        )
        self.ap.links["offboard"].hold = st.lockstep
        while sim.time_ns < st.duration_ns:
            t = sim.time_ns
            self._process_faults(t)
            stack_up = self._stack_up(t, st)
            self._capture(t, st, stack_up)
            if st.lockstep:
                self._exchange_lockstep(t, st, stack_up)
            else:
                self._exchange_realtime(t, st, stack_up)
            self.ap.step()
            st.tick += 1
            self._ground_truth(st)
            if self._ended(st):
                break
            if self.opt.progress is not None and st.tick % 240 == 0:
                self.opt.progress(sim.time_ns / st.duration_ns)
        # a frame set whose send came due goes out, and one the worker still renders is delivered
        # (recorded), as the harness's own render and send would have been before the end
        self._transmit_due(st, block=True)
        self._collect(st, block=True)
        self.tally.sim_end_ns = sim.time_ns

    def _process_faults(self, t: int) -> None:
        """The scenario's faults on the stack process itself (kill, hang) that are due."""
        for pf in self.faults.due_process_faults(t):
            if pf.kind == "kill_stack":
                self._event(t, "fault", "stack killed (scenario)")
                self.stack.kill_now()
            elif pf.kind == "hang_stack":
                self._event(t, "fault", "stack hung (scenario)")
                self.stack.pause()

    def _stack_up(self, t: int, st: _LoopState) -> bool:
        """Whether the stack runs and is connected; the first time it is not, say so and drop
        the frames in flight."""
        up = self.stack.alive() and self.server.connected
        if not up and st.stack_gone_at is None:
            st.stack_gone_at = t
            self.tally.stack_exit_code = self.stack.returncode
            self._event(t, "stack_exit", f"stack is gone (exit code {self.tally.stack_exit_code})")
            # a send that came due while the stack was up is tried, as it was then; the worker's
            # answer is read (and dropped) all the same
            self._transmit_due(st, block=True)
            self._collect(st, block=True)
            st.outstanding.clear()
            st.ready.clear()
            st.due = None
        return up

    def _capture(self, t: int, st: _LoopState, stack_up: bool) -> None:
        """Render the frame set due now (for a stack that is up); an unsent older one is dropped."""
        if t < st.next_capture:
            return
        if stack_up:
            if self._render_worker is not None and st.lockstep:
                self._transmit_due(st, block=True)  # the worker renders one frame set at a time
                self._collect(st, block=True)
            if st.ready:
                self.tally.frames_dropped += len(st.ready)
                st.ready.clear()
            if self._render_worker is not None and st.lockstep:
                wf = _WorkerFrame(st.seq, t)
                try:
                    self._render_worker.request(self.sim, depth=self.mono == "oracle")
                    st.worker_frame = wf
                    st.ready.append(wf)
                except RenderWorkerError as exc:
                    self._drop_render_worker(exc, st)
            if self._render_worker is None or not st.lockstep:
                st.ready.append((st.seq, t, self._render_frame_set(st.seq)))
            st.seq += 1
        st.next_capture += self.sc.frame_period_ns

    def _exchange_lockstep(self, t: int, st: _LoopState, stack_up: bool) -> None:
        """Wait at each due gate for the stack's answer, then send the next frame set.

        With a render worker, a frame set whose send is due goes out as soon as the worker has
        rendered it (checked every tick, while the physics steps on), with the telemetry held
        up to the tick it came due at; its gate waits for it, so the stack sees the same frames
        and telemetry, answered at the same sim times, as without the worker."""
        if stack_up:
            self._transmit_due(st, block=False)
        while stack_up and st.outstanding and st.outstanding[0][2] <= t:
            self._transmit_due(st, block=True)
            if not st.outstanding:
                break
            stack_up = self._gate(st.outstanding.popleft())
        if stack_up and st.ready and not st.outstanding:
            item = st.ready.popleft()
            if isinstance(item, _WorkerFrame):
                item.mark = self.ap.links["offboard"].held_count
                st.due = item
                st.outstanding.append((item.seq, item.capture_ns, item.capture_ns + self.sc.latency_ns))
                self._transmit_due(st, block=False)
            else:
                s, cap, imgs = item
                if self._send(s, cap, imgs):
                    st.outstanding.append((s, cap, cap + self.sc.latency_ns))

    def _exchange_realtime(self, t: int, st: _LoopState, stack_up: bool) -> None:
        """Wall-clock mode: send what is ready, count the acks that came, sleep to the pace."""
        self._service_stack()
        if stack_up and st.ready:
            item = st.ready.popleft()
            assert not isinstance(item, _WorkerFrame)  # no render worker in real time
            s, cap, imgs = item
            self._send(s, cap, imgs)
            while True:
                try:
                    ack = self.server.poll_ack()
                except FrameTransportError:
                    break
                if ack is None:
                    break
                self._count_ack(ack.answered)
        delay = st.wall0 + t / 1e9 / self.opt.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    def _ground_truth(self, st: _LoopState) -> None:
        """Collisions of this tick; the state, the goal test and the autopilot's events at the
        record rate."""
        for c in self.sim.collisions():
            other = c.role if c.obstacle_index is None else f"{c.role} #{c.obstacle_index}"
            self.tally.collisions.append((c.time_ns, [float(x) for x in c.position_enu_m], other))
            self._event(c.time_ns, "collision", f"hit {other} at {c.speed_mps:.2f} m/s")
            if self._recorder is not None:
                self._recorder.add_collision(c.time_ns, c.position_enu_m, other)
        if st.tick % st.rec_every == 0:
            self._record_state()
            self._drain_autopilot_events()

    def _ended(self, st: _LoopState) -> bool:
        """The end rules: a collision (when the scenario stops on one), landed for a while after
        flying, the stack gone for a while, or (campaigns) the goal reached a while ago."""
        now, ap = self.sim.time_ns, self.ap
        if self.tally.collisions and self.sc.stop_on_collision:
            return True
        if ap.armed:
            st.was_armed = True
        if st.was_armed and not ap.armed and ap.landed:
            st.landed_since = st.landed_since if st.landed_since is not None else now
            if now - st.landed_since > END_AFTER_LANDED_S * 1e9:
                return True
        if st.stack_gone_at is not None and now - st.stack_gone_at > AFTER_STACK_EXIT_S * 1e9:
            return True
        after = self.opt.end_after_goal_s
        if after is not None and self.tally.goal_time_ns is not None and now - self.tally.goal_time_ns > after * 1e9:
            self._event(now, "end", f"{after:.1f} s after the goal: outcome decided")
            return True
        return False

    def _send(self, seq: int, capture_ns: int, imgs: list[Image], telemetry_upto: int | None = None) -> bool:
        # The stack learns the autopilot's state up to now (or up to the tick the send came due
        # at: ``telemetry_upto`` held datagrams), together with the frame, and nothing newer
        # until the next frame: what it decides cannot depend on wall timing.
        self.ap.links["offboard"].release(telemetry_upto)
        try:
            self.server.send_frame_set(seq, capture_ns, imgs)
        except FrameTransportError as exc:
            self._event(self.sim.time_ns, "stack_lost", str(exc))
            return False
        self.tally.frames_sent += 1
        return True

    def _count_ack(self, answered: bool) -> None:
        if answered:
            self.tally.answered += 1
        else:
            self.tally.frames_skipped += 1

    def _gate(self, item: tuple[int, int, int]) -> bool:
        """Wait for the ack of one frame at its gate; False when the stack is gone or hung."""
        seq, capture_ns, _gate = item
        try:
            ack = self.server.wait_ack(
                self.opt.frame_timeout_s, service=self._service_stack, alive=self.stack.alive, wake=self._wake_socks()
            )
        except LockstepTimeout as exc:
            self._event(self.sim.time_ns, "stack_hung", f"frame {seq}: {exc}; stopping the stack")
            self.stack.stop(timeout_s=2.0)
            return False
        except FrameTransportError as exc:
            self._event(self.sim.time_ns, "stack_lost", f"frame {seq}: {exc}")
            return False
        if ack.seq != seq:
            self._event(self.sim.time_ns, "protocol", f"ack for frame {ack.seq} while waiting for {seq}")
        self._count_ack(ack.answered)
        self._service_stack()
        if ack.answered:
            arrived = wait_for_setpoint(
                capture_ns // 1_000_000, lambda ms: ms in self._setpoint_ms_seen, self._service_stack,
                wake=self._wake_socks(),
            )
            if not arrived:
                self._event(self.sim.time_ns, "protocol", f"frame {seq} acked as answered but no setpoint arrived")
        self._setpoint_ms_seen = {x for x in self._setpoint_ms_seen if x > capture_ns // 1_000_000}
        return True

    def _wake_socks(self) -> list[Any]:
        """The stack's MAVLink socket: a wait for the stack sleeps until it has sent something."""
        sock = self.ap.links["offboard"].sock
        return [] if sock is None else [sock]

    def _drain_autopilot_events(self) -> None:
        evs = self.ap.events
        while self._ap_events_seen < len(evs):
            ev_t, text = evs[self._ap_events_seen]
            self._ap_events_seen += 1
            self._event(int(ev_t), "autopilot", str(text))

    def _record_state(self) -> None:
        st = self.sim.true_state()
        pos = np.asarray(st.position_enu_m, dtype=float)
        vel = np.asarray(st.velocity_enu_mps, dtype=float)
        quat = np.asarray(st.quat_xyzw, dtype=float)
        self.tally.digest.add(self.sim.time_ns, pos, vel, quat)
        horiz = float(np.linalg.norm((pos - self.goal_enu)[:2]))
        if self.tally.goal_time_ns is None and horiz <= self.sc.goal_radius_m:
            self.tally.goal_time_ns = self.sim.time_ns
            self._event(self.sim.time_ns, "goal", f"within {self.sc.goal_radius_m} m of the goal")
        if self._recorder is not None:
            est = self.ap.estimate
            self._recorder.add_state(
                self.sim.time_ns,
                truth_position_enu=pos,
                truth_velocity_enu=vel,
                truth_quat_xyzw=quat,
                est_position_ned=np.asarray(est.position_ned, dtype=float),
                est_velocity_ned=np.asarray(est.velocity_ned, dtype=float),
                est_yaw_ned_rad=float(est.yaw),
                min_clearance_m=float(self.sim.min_clearance_m()),
            )

    # ---------------------------------------------------------------- teardown
    def _teardown(self) -> None:
        """Tell the stack the flight is over, stop it, close the frame server, the autopilot
        (tlog, links) and the simulation; each step runs even if an earlier one raised."""
        with contextlib.ExitStack() as release:
            release.callback(self.sim.close)
            release.callback(self._close_render_worker)
            release.callback(self.ap.close)
            release.callback(self._drain_autopilot_events)
            release.callback(self.server.close)
            self.server.send_end()
            if self.stack.alive():  # give it a moment to exit on its own after the end
                self.stack.wait(2.0)
            code = self.stack.stop(timeout_s=3.0)  # also after an exit of its own: closes its log
            if self.tally.stack_exit_code is None:
                self.tally.stack_exit_code = code

    def _finish(self, wall_s: float, error: str | None) -> FlightResult:
        summary = _summary(
            self.sc, self.seed, self.tally, wall_s=wall_s, error=error,
            stack_argv=self.stack_argv, start_enu=self.start_enu, goal_enu=self.goal_enu,
        )
        record = None
        if self._recorder is not None:
            record = self._recorder.close(summary)
        return FlightResult(summary=summary, out_dir=self.out, record=record, world=self.world)


def fly(scenario: Scenario, options: FlightOptions) -> FlightResult:
    """Fly one scenario; never raises for a failed flight (the summary says what happened,
    also when the flight could not be set up). Raises HilError only for a report folder it
    must not clear."""
    wall0 = time.monotonic()
    try:
        flight = Flight(scenario, options)
    except FlightSetupError as exc:
        seed = scenario.seed if options.seed is None else options.seed
        summary = _summary(scenario, seed, _Tally(), wall_s=time.monotonic() - wall0, error=str(exc))
        return FlightResult(summary=summary, out_dir=options.out_dir)
    return flight.run()
