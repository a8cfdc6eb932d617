"""What the harness says to the stack and reads back, shared by the flight runner and replay.

- :func:`stack_argv`: the stack's command line (its documented flags, docs/stack.md);
- :func:`named_value`: a NAMED_VALUE_FLOAT as (name, time in ns, value);
- :func:`wait_for_setpoint`: after an *answered* ack, the short wall-clock wait for the
  setpoint that answers the frame (it was sent before the ack, but on another socket).
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable, Sequence
from typing import Any

#: How long (wall) to wait for an answered frame's setpoint after its ack.
SETPOINT_WAIT_S = 0.5


def stack_argv(
    base: Sequence[str],
    *,
    mavlink_port: int,
    camera_url: str,
    calibration: str,
    goal_ned: Sequence[float],
    mono: str,
    seed: int,
    altitude_m: float | None = None,
    config: str | None = None,
    baseline: str | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    """``base`` (the stack's executable) plus the flags the harness always passes."""
    argv = list(base) + [
        "--mavlink", f"udpin:127.0.0.1:{mavlink_port}",
        "--camera", camera_url,
        "--calibration", str(calibration),
        "--goal", f"{goal_ned[0]:.3f},{goal_ned[1]:.3f}",
        "--mono", mono,
        "--seed", str(seed),
    ]  # fmt: skip
    if altitude_m is not None:
        argv += ["--altitude", f"{altitude_m:.3f}"]
    if config:
        argv += ["--config", config]
    if baseline:
        argv += ["--baseline", baseline]
    return argv + list(extra)


def named_value(m: Any) -> tuple[str, int, float]:
    """(name, time in ns, value) of a NAMED_VALUE_FLOAT (its time_boot_ms is the frame's capture time)."""
    name = m.name.decode() if isinstance(m.name, bytes) else str(m.name)
    return name.rstrip("\x00"), int(m.time_boot_ms) * 1_000_000, float(m.value)


def wait_for_setpoint(
    capture_ms: int,
    arrived: Callable[[int], bool],
    service: Callable[[], None],
    timeout_s: float = SETPOINT_WAIT_S,
    wake: Sequence[Any] = (),
) -> bool:
    """Run ``service()`` until ``arrived(capture_ms)`` or ``timeout_s`` (wall) passed; whether it arrived.

    Between tries it sleeps in ``select`` on ``wake`` (the socket the setpoint comes on) when
    given, so the wait takes no core from the stack; else it polls every 0.2 ms."""
    deadline = time.monotonic() + timeout_s
    while not arrived(capture_ms):
        if time.monotonic() >= deadline:
            return False
        if wake:
            select.select(list(wake), [], [], 0.01)
        else:
            time.sleep(0.0002)
        service()
    return True
