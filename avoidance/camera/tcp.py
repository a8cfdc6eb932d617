"""Stack-side client of the harness frame stream (format: ``avoidance.camera.wire``).

Reads frame sets (images up to the one flagged last), answers each with one HILA ack. A
header with payload_len 0 carries no image: a frame set whose cameras are all dropped
can be sent as one such header flagged last, so the stack still learns its capture time.
"""

from __future__ import annotations

import contextlib
import select
import socket
import time

import numpy as np

from avoidance.camera import wire
from avoidance.camera.base import FrameSet, Image
from avoidance.errors import CameraError, StreamEndedError


class TcpFrameSource:
    def __init__(self, host: str, port: int, connect_timeout_s: float = 30.0) -> None:
        self.address = (host, port)
        deadline = time.monotonic() + connect_timeout_s
        last_err: OSError | None = None
        while True:
            try:
                self.sock = socket.create_connection(self.address, timeout=5.0)
                break
            except OSError as exc:  # harness not listening yet: retry until the deadline
                last_err = exc
                if time.monotonic() > deadline:
                    raise CameraError(f"tcp://{host}:{port}: cannot connect: {last_err}") from exc
                select.select([], [], [], 0.1)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(None)
        self._buf = bytearray()
        self._pending: FrameSet | None = None
        self._acked: set[int] = set()
        self.ended = False

    def _fill(self, n: int, deadline: float | None) -> bool:
        while len(self._buf) < n:
            timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
            r, _, _ = select.select([self.sock], [], [], timeout)
            if not r:
                return False
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                self.ended = True
                raise StreamEndedError(f"tcp://{self.address[0]}:{self.address[1]}: harness closed the stream")
            self._buf.extend(chunk)
        return True

    def read(self, timeout_s: float) -> FrameSet | None:
        if self.ended:
            raise StreamEndedError("frame stream ended (HILE)")
        deadline = time.monotonic() + timeout_s
        while True:
            if not self._fill(wire.HEADER_SIZE, deadline):
                return None
            hd = wire.unpack_header(bytes(self._buf[: wire.HEADER_SIZE]))
            if hd.magic == wire.MAGIC_END:
                del self._buf[: wire.HEADER_SIZE]
                self.ended = True
                raise StreamEndedError("frame stream ended (HILE)")
            if hd.magic != wire.MAGIC_FRAME:
                raise CameraError(f"frame stream: unexpected {hd.magic!r} from the harness")
            # once a header is in, wait for its payload without a deadline (it is on its way)
            self._fill(wire.HEADER_SIZE + hd.payload_len, None)
            payload = bytes(self._buf[wire.HEADER_SIZE : wire.HEADER_SIZE + hd.payload_len])
            del self._buf[: wire.HEADER_SIZE + hd.payload_len]
            fs = self._pending
            if fs is None or fs.seq != hd.seq:
                if fs is not None:
                    raise CameraError(f"frame stream: seq {hd.seq} began before set {fs.seq} was flagged last")
                fs = FrameSet(seq=hd.seq)
                self._pending = fs
            if hd.flags & wire.FLAG_WANT_VIEW:
                fs.want_view = True
            if hd.payload_len:
                fs.add(Image(hd.camera_id, hd.seq, hd.capture_time_ns, hd.encoding, wire.decode_payload(hd, payload)))
            else:
                fs.marker_time_ns = hd.capture_time_ns
            if hd.last:
                self._pending = None
                return fs

    def ack(self, fs: FrameSet, answered: bool) -> None:
        if fs.seq in self._acked:
            raise CameraError(f"frame set {fs.seq} acked twice")
        self._acked.add(fs.seq)
        if len(self._acked) > 4096:
            self._acked = {s for s in self._acked if s > fs.seq - 1024}
        self.sock.sendall(wire.encode_ack(fs.seq, fs.capture_time_ns, answered))

    def publish_view(self, fs: FrameSet, images: list[tuple[int, int, np.ndarray]]) -> None:
        """The stack's view of ``fs`` ((camera id, wire.VIEW_*, H×W float32) each), sent before its ack."""
        parts = [wire.encode_view(cam, kind, fs.seq, fs.capture_time_ns, arr) for cam, kind, arr in images]
        if parts:
            self.sock.sendall(b"".join(parts))

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()

