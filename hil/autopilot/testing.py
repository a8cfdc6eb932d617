"""A lockstep MAVLink client for tests and scripts: drives the autopilot and talks to it.

Every wait is in sim time: ``step()`` advances the autopilot one tick, services its links
and reads what it sent.  Uses a real UDP socket and pymavlink, like any other client.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from hil.autopilot.autopilot import Autopilot, signing_timestamp_now


class LockstepClient:
    def __init__(
        self,
        ap: Autopilot,
        link: str = "offboard",
        signing_key: bytes | None = None,
        system_id: int = 255,
        component_id: int = 190,
    ) -> None:
        self.ap = ap
        self.link_name = link
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        ap.links[link].set_partner("127.0.0.1", self.port)
        self.mav = mavlink.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 7
            self.mav.signing.timestamp = signing_timestamp_now()
        self.last: dict[str, Any] = {}
        self.received: list[MAVLink_message] = []
        self.acks: list[tuple[int, int]] = []
        self.texts: list[str] = []
        self._chunks: dict[int, list[str]] = {}

    # pymavlink writes here
    def write(self, buf: bytes) -> None:
        self.sock.sendto(bytes(buf), ("127.0.0.1", self.ap.links[self.link_name].local_port))

    def send(self, msg: MAVLink_message) -> None:
        self.mav.send(msg)

    def send_raw(self, data: bytes) -> None:
        self.write(data)

    def poll(self) -> list[MAVLink_message]:
        out: list[MAVLink_message] = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            for m in self.mav.parse_buffer(data) or []:
                t = m.get_type()
                if t == "BAD_DATA":
                    continue
                out.append(m)
                self.last[t] = m
                if t == "COMMAND_ACK":
                    self.acks.append((int(m.command), int(m.result)))
                elif t == "STATUSTEXT":
                    self._text(m)
        self.received.extend(out)
        return out

    def _text(self, m: MAVLink_message) -> None:
        """STATUSTEXT, MAVLink 2 chunks (id != 0) joined: a chunk under 50 characters ends it."""
        text = str(m.text)
        tid = int(getattr(m, "id", 0) or 0)
        if tid == 0:
            self.texts.append(text)
            return
        parts = self._chunks.setdefault(tid, [])
        parts.append(text)
        if len(text) < 50:
            self.texts.append("".join(self._chunks.pop(tid)))

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.ap.step()
            self.ap.service_links([self.link_name])
            self.poll()

    def service(self) -> None:
        """Let the autopilot handle what was sent, at the current sim time, and read replies."""
        self.ap.service_links([self.link_name])
        self.poll()

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = self.ap.time_ns + int(timeout_s * 1e9)
        while self.ap.time_ns < end:
            self.step()
            if pred():
                return
        raise TimeoutError(f"timed out after {timeout_s} s of sim time waiting for {what}")

    def command(self, cmd: int, *params: float, target: tuple[int, int] = (1, 1)) -> int | None:
        """COMMAND_LONG now; the result of its COMMAND_ACK (None when there was none)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.acks.clear()
        self.send(mavlink.MAVLink_command_long_message(target[0], target[1], cmd, 0, *p))
        self.service()
        return next((r for c, r in self.acks if c == cmd), None)

    def set_param(self, name: str, wire_value: float, param_type: int) -> MAVLink_message | None:
        self.last.pop("PARAM_VALUE", None)
        self.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), wire_value, param_type))
        self.service()
        return self.last.get("PARAM_VALUE")

    def close(self) -> None:
        self.sock.close()
