"""One MAVLink 2 endpoint over UDP (non-blocking socket, pymavlink's common dialect).

Like PX4's UDP links the remote address is updated to whoever last sent to the local
port.  Signing uses pymavlink's MAVLink 2 signing; with a key, messages that change
state are accepted only when correctly signed (see ``STATE_CHANGING_IDS``).
"""

from __future__ import annotations

import socket
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot.config import LinkConfig
from hil.autopilot.errors import LinkError

# Messages that change the autopilot's state: rejected unsigned when a key is set.
STATE_CHANGING_IDS: frozenset[int] = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT,
        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink.MAVLINK_MSG_ID_PARAM_SET,
        mavlink.MAVLINK_MSG_ID_SET_MODE,
        mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL,
        mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
        mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
        mavlink.MAVLINK_MSG_ID_SETUP_SIGNING,
    }
)

MAX_DATAGRAMS_PER_SERVICE = 10_000

RecordFn = Callable[[bytes], None]


class _Writer:
    """The 'file' pymavlink writes packed messages to."""

    def __init__(self, link: UdpLink) -> None:
        self._link = link

    def write(self, buf: bytes) -> None:
        self._link._write(bytes(buf))


class UdpLink:
    def __init__(
        self,
        cfg: LinkConfig,
        system_id: int,
        component_id: int,
        signing_key: bytes | None,
        link_id: int,
        initial_signing_timestamp: int,
        record: RecordFn | None = None,
        on_reject: Callable[[str], None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.name = cfg.name
        self.remote: tuple[str, int] = (cfg.remote_host, cfg.remote_port)
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            sock.bind((cfg.local_host, cfg.local_port))
        except OSError as exc:
            raise LinkError(
                f"link {cfg.name!r}: cannot bind UDP {cfg.local_host}:{cfg.local_port}: {exc}"
            ) from exc
        self.sock: socket.socket | None = sock
        self.local_port: int = int(sock.getsockname()[1])
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self._record = record
        self._on_reject = on_reject
        self.enabled = True  # False while MAVLINK_SIGNAL failure is injected
        # Lockstep: while ``hold`` is set, outgoing datagrams queue until ``release()``, so a
        # stack never sees telemetry newer than the frame it is working on (see hil/runner).
        self.hold = False
        self._held: list[bytes] = []
        self.send_errors = 0
        self.packets_sent = 0
        self.signed = signing_key is not None
        if signing_key is not None:
            s = self.mav.signing
            s.secret_key = signing_key
            s.sign_outgoing = True
            s.link_id = link_id & 0xFF
            s.timestamp = initial_signing_timestamp
            s.allow_unsigned_callback = self._allow_unsigned

    @staticmethod
    def _allow_unsigned(_mav: object, msg_id: int) -> bool:
        return msg_id not in STATE_CHANGING_IDS

    def _write(self, buf: bytes) -> None:
        if self.sock is None or not self.enabled:
            return
        if self.hold:
            self._held.append(buf)
            return
        self._send_now(buf)

    def release(self) -> None:
        """Send every datagram queued while ``hold`` was set, in order."""
        held, self._held = self._held, []
        for buf in held:
            self._send_now(buf)

    def _send_now(self, buf: bytes) -> None:
        if self.sock is None:
            return
        try:
            self.sock.sendto(buf, self.remote)
            self.packets_sent += 1
        except OSError:
            self.send_errors += 1  # nobody listening (ICMP refused), buffer full, ...
            return
        if self._record is not None:
            self._record(buf)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        if not self.enabled:
            return
        self.mav.send(msg)

    def receive(self) -> list[tuple[bytes, bool]]:
        """All datagrams waiting now (data, from_new_sender)."""
        out: list[tuple[bytes, bool]] = []
        if self.sock is None:
            return out
        for _ in range(MAX_DATAGRAMS_PER_SERVICE):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # ICMP from an earlier send to a closed port
            except OSError:
                break
            if not self.enabled:
                continue  # MAVLINK_SIGNAL failure: the link is deaf
            new = (addr[0], int(addr[1])) != self.remote
            self.remote = (addr[0], int(addr[1]))
            out.append((data, new))
        return out

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
