"""One MAVLink 2 endpoint over UDP (non-blocking socket, pymavlink's common dialect).

Partner: like PX4 (``src/modules/mavlink/mavlink_receiver.cpp``, ``MavlinkReceiver::run``:
``get_client_source_initialized`` / ``set_client_source_initialized``, "partner IP"), the
link sends to its configured remote address until a partner is known, then fixes the
partner once and never changes it: a datagram from another address is still handled (PX4
handles it too) but the stream does not follow it.  PX4 latches on the first datagram; the
emulator latches on the first datagram that carries a valid MAVLink packet (good CRC and,
with a signing key, a good signature), so a stray or garbled first datagram cannot take it.

Signing: pymavlink's MAVLink 2 signing.  With a key, unsigned messages are accepted only
when PX4's sign control accepts them (``src/modules/mavlink/mavlink_sign_control.cpp``,
``MavlinkSignControl::accept_unsigned``: RADIO_STATUS, ADSB_VEHICLE, COLLISION); everything
else, HEARTBEAT and PARAM_REQUEST_LIST included, must be signed.
"""

from __future__ import annotations

import socket
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from hil.autopilot.config import LinkConfig
from hil.autopilot.errors import LinkError

# The messages PX4 accepts unsigned while signing is on (mavlink_sign_control.cpp,
# ``unsigned_messages``): with a key set, everything else must be signed.
UNSIGNED_ACCEPTED_IDS: frozenset[int] = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink.MAVLINK_MSG_ID_COLLISION,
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
    """One MAVLink endpoint: a non-blocking UDP socket, its pymavlink codec and partner.

    Owns the socket, the partner address (fixed once, as PX4 does), MAVLink 1/2 and signing
    state, and the queue of datagrams held while ``hold`` is set (lockstep). It encodes,
    sends and receives; what a message means is the receiver's and the autopilot's business.
    """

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
        self.partner_latched = False  # PX4: client source initialised
        # PX4 MAV_PROTO_VER 0: MAVLink 1 until a MAVLink 2 packet arrives (always 2 when signing).
        self.mavlink2 = signing_key is not None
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
        return msg_id in UNSIGNED_ACCEPTED_IDS

    def set_partner(self, host: str, port: int) -> None:
        """Fix the partner now (a client that knows its address, like PX4's ``-o``/``-t``)."""
        self.remote = (host, int(port))
        self.partner_latched = True

    def latch_partner(self, addr: tuple[str, int]) -> bool:
        """Take ``addr`` as the partner if none is fixed yet; True when it is the partner."""
        if not self.partner_latched:
            self.remote = (addr[0], int(addr[1]))
            self.partner_latched = True
        return (addr[0], int(addr[1])) == self.remote

    def _write(self, buf: bytes) -> None:
        if self.sock is None or not self.enabled:
            return
        if self.hold:
            self._held.append(buf)
            return
        self._send_now(buf)

    @property
    def held_count(self) -> int:
        """Datagrams queued while ``hold`` is set, not sent yet."""
        return len(self._held)

    def release(self, upto: int | None = None) -> None:
        """Send every datagram queued while ``hold`` was set (the first ``upto`` of them when
        given: those queued before a point in time), in order."""
        n = len(self._held) if upto is None else max(0, min(int(upto), len(self._held)))
        held, self._held = self._held[:n], self._held[n:]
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

    def send(self, msg: mavlink.MAVLink_message, force_mavlink2: bool = False) -> None:
        if not self.enabled:
            return
        if self.mavlink2 or force_mavlink2:
            self.mav.send(msg)
        elif msg.id <= 255:  # a MAVLink 1 frame has an 8-bit id: PX4 sends no others then
            self.mav.send(msg, force_mavlink1=True)

    def receive(self) -> list[tuple[bytes, tuple[str, int]]]:
        """All datagrams waiting now, with their sender; the partner is not changed here."""
        out: list[tuple[bytes, tuple[str, int]]] = []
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
            out.append((data, (addr[0], int(addr[1]))))
        return out

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
