"""Harness side of the camera-frame transport (see docs/interfaces.md, "Frame transport").

The harness listens on TCP, the stack connects. Each message is a fixed 40-byte little-endian
header followed by ``payload_len`` bytes of pixels. A *frame set* is every image of one capture
(both cameras, optionally ground-truth depth); its last image carries flag bit 0. The stack
answers each frame set with an ``HILA`` header (encoding 0 answered, 1 skipped). When the
harness asks for it (flag bit 1 on a frame's images), the stack sends its view of that frame
before the ack: ``HILV`` headers, each with one H×W float32 image (refined depth or
superpixel weights of one camera).
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.errors import FrameTransportError, LockstepTimeout

HEADER = "<4sHBBHHqqIII"
_HEADER = struct.Struct(HEADER)
HEADER_SIZE = _HEADER.size
VERSION = 1
MAGIC_FRAME = b"HILF"
MAGIC_ACK = b"HILA"
MAGIC_END = b"HILE"
MAGIC_VIEW = b"HILV"
ENC_RGB8 = 0
ENC_DEPTH32F = 1
FLAG_LAST = 1
FLAG_WANT_VIEW = 2
VIEW_DEPTH = 0
VIEW_WEIGHTS = 1
ACK_ANSWERED = 0
ACK_SKIPPED = 1
CAM_LEFT = 0
CAM_RIGHT = 1


@dataclass(frozen=True)
class Image:
    """One image of a frame set."""

    camera_id: int
    encoding: int
    data: np.ndarray
    capture_time_ns: int | None = None  # None: the frame set's capture time (a skewed camera differs)


@dataclass(frozen=True)
class Ack:
    seq: int
    capture_time_ns: int
    status: int

    @property
    def answered(self) -> bool:
        return self.status == ACK_ANSWERED


def pack_header(
    magic: bytes,
    *,
    camera_id: int = 0,
    encoding: int = 0,
    flags: int = 0,
    seq: int = 0,
    capture_time_ns: int = 0,
    width: int = 0,
    height: int = 0,
    payload_len: int = 0,
) -> bytes:
    return _HEADER.pack(
        magic, VERSION, camera_id, encoding, flags, 0, seq, capture_time_ns, width, height, payload_len
    )


def unpack_header(buf: bytes) -> tuple[bytes, int, int, int, int, int, int, int, int, int]:
    """(magic, version, camera_id, encoding, flags, seq, capture_time_ns, width, height, payload_len)."""
    if len(buf) != HEADER_SIZE:
        raise FrameTransportError(f"header must be {HEADER_SIZE} bytes, got {len(buf)}")
    magic, version, cam, enc, flags, _res, seq, t_ns, w, h, n = _HEADER.unpack(buf)
    if magic not in (MAGIC_FRAME, MAGIC_ACK, MAGIC_END, MAGIC_VIEW):
        raise FrameTransportError(f"bad magic {magic!r} in frame-transport header")
    if version != VERSION:
        raise FrameTransportError(f"frame-transport version {version} not supported (want {VERSION})")
    return magic, version, cam, enc, flags, seq, t_ns, w, h, n


@dataclass(frozen=True)
class View:
    """One image of the stack's view of a frame (``HILV``): refined depth or superpixel weights."""

    seq: int
    capture_time_ns: int
    camera_id: int
    kind: int  # VIEW_DEPTH | VIEW_WEIGHTS
    data: np.ndarray  # H×W float32


def encode_image(img: Image) -> tuple[int, int, bytes]:
    """(width, height, payload bytes) of an image, checking dtype and shape against its encoding."""
    a = img.data
    if img.encoding == ENC_RGB8:
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise FrameTransportError(f"rgb8 image must be HxWx3 uint8, got {a.dtype} {a.shape}")
    elif img.encoding == ENC_DEPTH32F:
        if a.dtype != np.float32 or a.ndim != 2:
            raise FrameTransportError(f"32FC1 image must be HxW float32, got {a.dtype} {a.shape}")
    else:
        raise FrameTransportError(f"unknown encoding {img.encoding}")
    h, w = a.shape[:2]
    return w, h, np.ascontiguousarray(a).tobytes()


class FrameServer:
    """Listens for one stack connection, sends frame sets, receives acks."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
        except OSError as exc:
            self._listener.close()
            raise FrameTransportError(f"cannot listen on {host}:{port}: {exc}") from exc
        self._listener.listen(1)
        self.host = host
        self.port: int = self._listener.getsockname()[1]
        self._conn: socket.socket | None = None
        self._rx = bytearray()
        self.bytes_sent = 0
        #: called with each View the stack sends; while set, every frame asks for the view
        self.on_view: Callable[[View], None] | None = None

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    @property
    def connected(self) -> bool:
        return self._conn is not None

    def wait_for_client(self, timeout_s: float, alive: Callable[[], bool] | None = None) -> None:
        """Block until the stack connects (its readiness probe); fail early if ``alive()`` turns false."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if alive is not None and not alive():
                raise FrameTransportError("the stack exited before connecting to the frame server")
            r, _, _ = select.select([self._listener], [], [], 0.05)
            if r:
                conn, _addr = self._listener.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._conn = conn
                return
        raise FrameTransportError(f"the stack did not connect to {self.url} within {timeout_s:.0f} s")

    def send_frame_set(self, seq: int, capture_time_ns: int, images: Sequence[Image]) -> None:
        """Send every image of one capture; an empty ``images`` sends a header-only set (all dropped)."""
        if self._conn is None:
            raise FrameTransportError("no stack connected")
        parts: list[bytes] = []
        if not images:
            parts.append(
                pack_header(MAGIC_FRAME, camera_id=255, flags=FLAG_LAST, seq=seq, capture_time_ns=capture_time_ns)
            )
        want = FLAG_WANT_VIEW if self.on_view is not None else 0
        for i, img in enumerate(images):
            w, h, payload = encode_image(img)
            flags = (FLAG_LAST if i == len(images) - 1 else 0) | want
            parts.append(
                pack_header(
                    MAGIC_FRAME,
                    camera_id=img.camera_id,
                    encoding=img.encoding,
                    flags=flags,
                    seq=seq,
                    capture_time_ns=capture_time_ns if img.capture_time_ns is None else img.capture_time_ns,
                    width=w,
                    height=h,
                    payload_len=len(payload),
                )
            )
            parts.append(payload)
        data = b"".join(parts)
        try:
            self._conn.sendall(data)
        except OSError as exc:
            self._drop()
            raise FrameTransportError(f"sending frame set {seq} failed: {exc}") from exc
        self.bytes_sent += len(data)

    def poll_ack(self) -> Ack | None:
        """Non-blocking: the next ack if one has fully arrived (view images before it go to ``on_view``)."""
        if self._conn is None:
            raise FrameTransportError("no stack connected")
        while True:
            if len(self._rx) >= HEADER_SIZE:
                magic, _v, cam, enc, _fl, seq, t_ns, w, h, n = unpack_header(bytes(self._rx[:HEADER_SIZE]))
                if magic == MAGIC_VIEW:
                    if self._take_view(cam, enc, seq, t_ns, w, h, n):
                        continue
                elif magic != MAGIC_ACK or n != 0:
                    raise FrameTransportError(f"expected an ack from the stack, got {magic!r} with {n} payload bytes")
                else:
                    del self._rx[:HEADER_SIZE]
                    if enc not in (ACK_ANSWERED, ACK_SKIPPED):
                        raise FrameTransportError(f"ack for frame {seq} has unknown status {enc}")
                    return Ack(seq, t_ns, enc)
            r, _, _ = select.select([self._conn], [], [], 0)
            if not r:
                return None
            try:
                chunk = self._conn.recv(4096)
            except OSError as exc:
                self._drop()
                raise FrameTransportError(f"frame socket failed: {exc}") from exc
            if not chunk:
                self._drop()
                raise FrameTransportError("the stack closed the frame connection")
            self._rx.extend(chunk)

    def _take_view(self, cam: int, kind: int, seq: int, t_ns: int, w: int, h: int, n: int) -> bool:
        """Consume one complete HILV message from the buffer; False while its payload is incomplete."""
        if n != w * h * 4 or kind not in (VIEW_DEPTH, VIEW_WEIGHTS):
            raise FrameTransportError(f"view of frame {seq}: kind {kind}, {w}x{h} with {n} payload bytes")
        if len(self._rx) < HEADER_SIZE + n:
            return False
        arr = np.frombuffer(bytes(self._rx[HEADER_SIZE : HEADER_SIZE + n]), dtype="<f4").reshape(h, w)
        del self._rx[: HEADER_SIZE + n]
        if self.on_view is not None:
            self.on_view(View(seq, t_ns, cam, kind, arr.astype(np.float32)))
        return True

    def wait_ack(
        self,
        timeout_s: float,
        service: Callable[[], None] | None = None,
        alive: Callable[[], bool] | None = None,
        wake: Sequence[Any] = (),
    ) -> Ack:
        """Block (wall clock, the runner's watchdog) until the next ack; ``service()`` runs while waiting.

        The wait sleeps in ``select`` on the frame socket and on ``wake`` (e.g. the autopilot's
        MAVLink socket, so the stack's messages are serviced as they come) instead of polling:
        a polling harness would take a core from the stack it is waiting for."""
        deadline = time.monotonic() + timeout_s
        while True:
            ack = self.poll_ack()
            if ack is not None:
                return ack
            if service is not None:
                service()
            if alive is not None and not alive():
                # one last look: the stack may have acked and exited
                ack = self.poll_ack()
                if ack is not None:
                    return ack
                raise FrameTransportError("the stack exited while a frame was outstanding")
            if time.monotonic() > deadline:
                raise LockstepTimeout(f"no answer from the stack within {timeout_s:.1f} s (wall)")
            assert self._conn is not None
            select.select([self._conn, *wake], [], [], 0.02 if wake else 0.0005)

    def _drop(self) -> None:
        """Forget a broken connection (``connected`` turns false)."""
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.close()
            self._conn = None

    def send_end(self) -> None:
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.sendall(pack_header(MAGIC_END, flags=FLAG_LAST))

    def close(self) -> None:
        if self._conn is not None:
            try:
                self._conn.close()
            finally:
                self._conn = None
        self._listener.close()

    def __enter__(self) -> FrameServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
