"""The stack's main loop: frame sets in, setpoints and acks out.

Lockstep rules (docs/interfaces.md): the stack's clock is the capture time of the frame it
processes; every frame set gets exactly one ack, sent AFTER that frame's setpoint (or
"skipped" when no setpoint answers it) — also when handling the frame raised; mode and arm
commands are sent while the frame is still unacked, so the harness (frozen at the gate)
answers them before time moves on.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from avoidance.calibration import RigCalibration
from avoidance.camera.base import CameraSource, FrameSet, Image
from avoidance.command import Setpoint
from avoidance.config import StackConfig
from avoidance.errors import (
    ArmingRefusedError,
    CamerasNeverUpError,
    LandFailedError,
    NoAutopilotError,
    OffboardLostError,
    OffboardRefusedError,
    TakeoffFailedError,
)
from avoidance.health import FrameHealthMonitor
from avoidance.mavlink_client import PX4_MAIN_MODE_OFFBOARD, OffboardClient, mavlink
from avoidance.mono import MonoDepthEstimator
from avoidance.pipeline import AvoidancePipeline, Perception
from avoidance.view import ViewMaker

log = logging.getLogger("avoidance")


class Phase(enum.Enum):
    WAIT_AUTOPILOT = "wait_autopilot"
    WAIT_ESTIMATE = "wait_estimate"
    CLIMB = "climb"
    WARMUP = "warmup"
    FLY = "fly"
    LANDING = "landing"
    DONE = "done"


@dataclass(frozen=True)
class MissionResult:
    frames: int
    answered: int
    reached_goal: bool


@dataclass(frozen=True)
class _FrameContext:
    """What every phase handler needs of one frame set."""

    fs: FrameSet
    t_ns: int
    ms: int
    good: dict[int, Image]
    critical: bool
    wall0: float


class StackApp:
    """The avoidance mission on the drone: wait for the autopilot and its estimate, arm, take
    off, warm up, fly to the goal avoiding obstacles, land.

    Owns the mission phase, the perception pipeline (depth, refinement, steering) and the
    camera-health monitor; drives the camera source (one ack per frame set) and the offboard
    client. Its clock is the capture time of the frame it handles (the autopilot's clock when
    no frame comes); wall time only bounds start-up waits. It must not touch the autopilot's
    state other than through MAVLink commands and setpoints, nor read anything of the
    harness: the same code flies the real drone.
    """

    def __init__(
        self,
        cfg: StackConfig,
        calib: RigCalibration,
        source: CameraSource,
        client: OffboardClient,
        mono: MonoDepthEstimator,
        goal_ne_m: tuple[float, float],
        baseline: str | None = None,
    ) -> None:
        if baseline not in (None, "straight"):
            raise ValueError(f"baseline '{baseline}': expected None or 'straight'")
        self.baseline = baseline
        self.cfg = cfg
        self.source = source
        self.client = client
        self.mono = mono
        self.goal = goal_ne_m
        self.pipeline = AvoidancePipeline(calib, cfg, mono)
        self._view: ViewMaker | None = None  # made when a producer first asks for the view
        self.health = FrameHealthMonitor(cfg.health)
        self.phase = Phase.WAIT_AUTOPILOT
        self._t_phase_ns = 0
        self._first_ns: int | None = None
        self._start_wall = time.monotonic()
        self._cameras_up = False
        self._last_sp: Setpoint | None = None
        self._last_good_sp: Setpoint | None = None  # the last command computed from a good image
        self._offboard_seen = False
        self._not_offboard_since: int | None = None
        self._last_frame_ns = 0
        self._critical_sent_ms = -1
        self.frames = 0
        self.answered = 0

    # ------------------------------------------------------------------ helpers
    def _enter(self, phase: Phase, t_ns: int) -> None:
        log.info("phase %s -> %s at t=%.3f s", self.phase.value, phase.value, t_ns * 1e-9)
        self.phase, self._t_phase_ns = phase, t_ns

    def _check_wall_timeouts(self) -> None:
        waited = time.monotonic() - self._start_wall
        if self.client.ap.system is None and waited > self.cfg.mavlink.autopilot_timeout_s:
            raise NoAutopilotError(
                f"no autopilot heartbeat on {self.client.url} within {self.cfg.mavlink.autopilot_timeout_s} s"
            )
        if not self._cameras_up and waited > self.cfg.mavlink.camera_startup_timeout_s:
            raise CamerasNeverUpError(
                f"no good frame from the cameras within {self.cfg.mavlink.camera_startup_timeout_s} s"
            )

    def _hold_yaw(self, capture_ms: int | None = None) -> float:
        """The autopilot's yaw at or before ``capture_ms`` (never one from the future);
        the newest when no time is given; else the last commanded heading."""
        yaws = self.client.ap.yaws
        if capture_ms is None:
            if yaws:
                return yaws[-1][1]
        else:
            y = next((yaw for (ms, yaw) in reversed(yaws) if ms <= capture_ms), None)
            if y is not None:
                return y
        return self.pipeline.heading.psi_prev or 0.0

    def _publish_view(self, fs: FrameSet, per: Perception, altitude_m: float) -> None:
        """Send the frame's refined depth and superpixel weights to the producer (before the ack)."""
        publish = getattr(self.source, "publish_view", None)
        if publish is None:
            return
        if self._view is None:
            self._view = ViewMaker(self.pipeline.calib, self.cfg.avoid)
        self.pipeline.view_labels(per)
        publish(fs, self._view.images(per, altitude_m))

    # ------------------------------------------------------------------ main loop
    def run(self) -> MissionResult:
        self.client.heartbeat()
        while self.phase is not Phase.DONE:
            fs = self.source.read(timeout_s=0.1)
            if fs is None:
                self.client.poll()
                self._check_wall_timeouts()
                self._no_frames()
                continue
            answered = False
            try:
                answered = self._on_frame(fs)
            finally:
                self.source.ack(fs, answered)
                self.frames += 1
                self.answered += int(answered)
        return MissionResult(self.frames, self.answered, True)

    def _no_frames(self) -> None:
        """No frame set for a while: with the autopilot's clock past the dropout timeout,
        command zero velocity and report CRITICAL (time = the autopilot's time)."""
        if self.phase is not Phase.FLY:
            return
        now_ms = self.client.ap.newest_ms
        if (now_ms * 1_000_000 - self._last_frame_ns) > self.cfg.health.dropout_timeout_s * 1e9:
            self.client.heartbeat_due(now_ms * 1_000_000, critical=True)
            if now_ms != self._critical_sent_ms:
                self.client.setpoint(now_ms, 0.0, 0.0, 0.0, self._hold_yaw(now_ms))
                self._critical_sent_ms = now_ms

    def _on_frame(self, fs: FrameSet) -> bool:
        """One frame set: health, heartbeat, then the handler of the mission phase. A handler
        returns whether the frame was answered, or None when it moved the mission on to a
        phase that handles this same frame too (autopilot found -> wait for the estimate;
        altitude reached -> warm-up)."""
        f = self._frame_context(fs)
        handlers: dict[Phase, Callable[[_FrameContext], bool | None]] = {
            Phase.WAIT_AUTOPILOT: self._on_wait_autopilot,
            Phase.WAIT_ESTIMATE: self._on_wait_estimate,
            Phase.CLIMB: self._on_climb,
            Phase.WARMUP: self._on_warmup,
            Phase.FLY: lambda c: self._fly(c.fs, c.good, c.critical, c.t_ns, c.wall0),
            Phase.LANDING: self._on_landing,
        }
        while True:
            handler = handlers.get(self.phase)
            if handler is None:
                return False
            before = self.phase
            answered = handler(f)
            if answered is not None:
                return answered
            if self.phase is before:  # a handler that falls through must have moved the phase on
                return False

    def _frame_context(self, fs: FrameSet) -> _FrameContext:
        wall0 = time.perf_counter()
        t_ns = fs.capture_time_ns
        self._last_frame_ns = max(self._last_frame_ns, t_ns)
        if self._first_ns is None:
            self._first_ns = t_ns
        self.client.poll()
        report = self.health.check(fs)
        good = dict(report.good)
        if self.mono.name == "oracle":
            for c in list(good):
                if c not in fs.depth:
                    report.reasons[c] = "no oracle depth"
                    del good[c]
        if good:
            self._cameras_up = True
        critical = report.critical or (self._cameras_up and not good and self.health.is_critical(t_ns))
        self.client.heartbeat_due(t_ns, critical)
        for c, why in report.reasons.items():
            log.debug("t=%.3f camera %d dropout: %s", t_ns * 1e-9, c, why)
        self._check_wall_timeouts()
        return _FrameContext(fs, t_ns, t_ns // 1_000_000, good, critical, wall0)

    def _on_wait_autopilot(self, f: _FrameContext) -> bool | None:
        ap = self.client.ap
        if ap.system is None:
            return False
        log.info("autopilot sys %s comp %s", ap.system, ap.component)
        self._enter(Phase.WAIT_ESTIMATE, f.t_ns)
        return None

    def _on_wait_estimate(self, f: _FrameContext) -> bool | None:
        mcfg = self.cfg.mavlink
        if not (self.client.estimate_healthy() and self._cameras_up):
            if f.t_ns - self._t_phase_ns > mcfg.estimate_timeout_s * 1e9:
                if not self._cameras_up:
                    raise CamerasNeverUpError("the cameras gave no good frame before take-off")
                raise NoAutopilotError(f"no healthy position estimate within {mcfg.estimate_timeout_s} s")
            return False
        res = self.client.arm()
        if res != mavlink.MAV_RESULT_ACCEPTED:
            texts = self.client.ap.status_texts[-3:]
            raise ArmingRefusedError(f"arming refused (MAV_RESULT {res}); autopilot said: {texts}")
        res = self.client.takeoff(self.cfg.avoid.altitude_m)
        if res != mavlink.MAV_RESULT_ACCEPTED:
            raise TakeoffFailedError(f"take-off refused (MAV_RESULT {res})")
        self._enter(Phase.CLIMB, f.t_ns)
        return False

    def _on_climb(self, f: _FrameContext) -> bool | None:
        mcfg = self.cfg.mavlink
        pose, _yaw = self.client.pose_at(f.ms)
        if pose is not None and -pose.position_ned_m[2] >= 0.9 * self.cfg.avoid.altitude_m:
            self._enter(Phase.WARMUP, f.t_ns)
            return None
        if f.t_ns - self._t_phase_ns > mcfg.takeoff_timeout_s * 1e9:
            raise TakeoffFailedError(f"altitude {self.cfg.avoid.altitude_m} m not reached in {mcfg.takeoff_timeout_s} s")
        return False

    def _on_warmup(self, f: _FrameContext) -> bool | None:
        mcfg = self.cfg.mavlink
        pose, yaw = self.client.pose_at(f.ms)
        if f.good and self.baseline is None:
            # feed the refinement while hovering, so s and t have converged when FLY starts
            rgb = {c: im.data for c, im in f.good.items()}
            depth = {c: f.fs.depth[c].data for c in f.good if c in f.fs.depth}
            alt = -pose.position_ned_m[2] if pose is not None else None
            if self.cfg.corridor.evade_s > 0 and pose is not None and yaw is not None:
                # walkers: the tracker and the law's memory start while hovering, so a walker
                # crossing in front at the start is known when FLY begins (its setpoint unused)
                self.pipeline.step(rgb, depth or None, f.t_ns, pose.position_ned_m, yaw, self.goal,
                                   pose.velocity_ned_mps, self.client.tilt_at(f.ms))
            else:
                self.pipeline.perceive(rgb, depth or None, f.t_ns, alt)
        self.client.setpoint(f.ms, 0.0, 0.0, 0.0, yaw if yaw is not None else self._hold_yaw(f.ms))
        if f.t_ns - self._t_phase_ns >= mcfg.offboard_warmup_s * 1e9:
            res = self.client.set_offboard()
            if res != mavlink.MAV_RESULT_ACCEPTED:
                raise OffboardRefusedError(f"OFFBOARD refused (MAV_RESULT {res})")
            self._enter(Phase.FLY, f.t_ns)
        return True

    def _on_landing(self, f: _FrameContext) -> bool | None:
        ap, mcfg = self.client.ap, self.cfg.mavlink
        if ap.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND or not ap.armed:
            self._enter(Phase.DONE, f.t_ns)
        elif f.t_ns - self._t_phase_ns > mcfg.land_timeout_s * 1e9:
            raise LandFailedError(f"not landed {mcfg.land_timeout_s} s after MAV_CMD_NAV_LAND")
        return False

    def _fly(self, fs: FrameSet, good: dict[int, Image], critical: bool, t_ns: int, wall0: float) -> bool:
        ap = self.client.ap
        ms = t_ns // 1_000_000
        if ap.main_mode == PX4_MAIN_MODE_OFFBOARD:
            self._offboard_seen, self._not_offboard_since = True, None
        elif self._offboard_seen:
            self._not_offboard_since = self._not_offboard_since or t_ns
            if t_ns - self._not_offboard_since > 1e9:
                raise OffboardLostError(f"autopilot left OFFBOARD (custom_mode {ap.custom_mode:#x})")
        pose, yaw = self.client.pose_at(ms)
        position = pose.position_ned_m if pose is not None else (0.0, 0.0, -self.cfg.avoid.altitude_m)
        yaw_rad = yaw if yaw is not None else self._hold_yaw(ms)
        tele: dict[str, float] = {}
        seen: Perception | None = None
        if critical:
            sp = Setpoint(0.0, 0.0, 0.0, yaw_rad, 0.0, 1.0, False)
            tele = {"p_coll": 1.0, "v_d": 0.0, "psi_t": yaw_rad}
        elif self.baseline == "straight":
            # the "no avoidance" baseline: same mission and controller, depth ignored
            # (δ = 0, p_coll = 0: V_max toward the goal, altitude held)
            sp = self.pipeline.heading.step(0.0, 0.0, 0.0, position, yaw_rad, self.goal, t_ns)
            tele = {"p_coll": sp.p_coll, "v_d": sp.v_d_mps, "psi_t": sp.yaw_rad, "delta_h": 0.0, "delta_v": 0.0}
        elif good:
            rgb = {c: im.data for c, im in good.items()}
            depth = {c: fs.depth[c].data for c in good if c in fs.depth}
            vel = pose.velocity_ned_mps if pose is not None else None
            r = self.pipeline.step(rgb, depth or None, t_ns, position, yaw_rad, self.goal, vel, self.client.tilt_at(ms))
            sp = r.setpoint
            seen = r.perception
            self._last_good_sp = sp
            f = self.pipeline.filter
            tele = {
                "p_coll": sp.p_coll,
                "v_d": sp.v_d_mps,
                "psi_t": sp.yaw_rad,
                "delta_h": r.delta_t,
                "delta_v": r.delta_v,
                "scale_s": f.scale,
                "offset_t": f.offset_m,
            }
        elif self._last_good_sp is not None:
            # both cameras bad, still inside the dropout timeout: brake linearly from the last
            # good command to zero at the timeout (blind flight ends by the time it turns critical)
            lasts = [c.last_good_ns for c in self.health.cams.values() if c.last_good_ns is not None]
            since_s = (t_ns - max(lasts)) * 1e-9 if lasts else math.inf
            k = max(0.0, 1.0 - since_s / self.cfg.health.dropout_timeout_s)
            last = self._last_good_sp
            sp = Setpoint(k * last.vn_mps, k * last.ve_mps, k * last.vd_mps, last.yaw_rad, k * last.v_d_mps, last.p_coll, False)
        else:
            sp = Setpoint(0.0, 0.0, 0.0, yaw_rad, 0.0, 0.0, False)
        self.client.setpoint(ms, sp.vn_mps, sp.ve_mps, sp.vd_mps, sp.yaw_rad)
        tele["lat_ms"] = (time.perf_counter() - wall0) * 1000.0
        self.client.telemetry(ms, tele)
        if fs.want_view and seen is not None:
            self._publish_view(fs, seen, -position[2])
        self._last_sp = sp
        if sp.at_goal and not critical:
            res = self.client.land()
            if res != mavlink.MAV_RESULT_ACCEPTED:
                raise LandFailedError(f"MAV_CMD_NAV_LAND refused (MAV_RESULT {res})")
            self._enter(Phase.LANDING, t_ns)
        if not math.isfinite(sp.vn_mps + sp.ve_mps + sp.vd_mps + sp.yaw_rad):
            log.error("non-finite setpoint %s", sp)
        return True
