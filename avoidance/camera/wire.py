"""The harness -> stack frame transport (docs/interfaces.md, "Frame transport"): the stack's
one definition of its struct format. The harness writes it with its own copy
(``hil.frames_server``: hil may not import the stack, nor the stack hil);
tests/unit/hil/test_frames_wire_contract.py holds the two to the same bytes both ways.

Header, little-endian ``<4sHBBHHqqIII`` (40 bytes): magic, version, camera_id, encoding,
flags, reserved, seq, capture_time_ns, width, height, payload_len.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from avoidance.errors import CameraError

HEADER = struct.Struct("<4sHBBHHqqIII")
HEADER_SIZE = HEADER.size  # 40
VERSION = 1
MAGIC_FRAME = b"HILF"
MAGIC_ACK = b"HILA"
MAGIC_END = b"HILE"
MAGIC_VIEW = b"HILV"  # stack -> harness: one image of the stack's view of a frame, before its ack
FLAG_LAST = 0x1
FLAG_WANT_VIEW = 0x2  # on a frame's images: the harness wants the stack's view of this frame
ACK_ANSWERED = 0
ACK_SKIPPED = 1
ENC_RGB8 = 0
ENC_DEPTH32F = 1
_BYTES_PER_PIXEL = {ENC_RGB8: 3, ENC_DEPTH32F: 4}
#: kinds of view image (in the header's encoding field); every payload is H×W float32 LE
VIEW_DEPTH = 0  # refined depth, metres
VIEW_WEIGHTS = 1  # weight of each pixel's superpixel in the command law (dimensionless)

assert HEADER_SIZE == 40


@dataclass(frozen=True)
class Header:
    magic: bytes
    version: int
    camera_id: int
    encoding: int
    flags: int
    seq: int
    capture_time_ns: int
    width: int
    height: int
    payload_len: int

    @property
    def last(self) -> bool:
        return bool(self.flags & FLAG_LAST)


def pack_header(h: Header) -> bytes:
    return HEADER.pack(
        h.magic, h.version, h.camera_id, h.encoding, h.flags, 0, h.seq, h.capture_time_ns, h.width, h.height, h.payload_len
    )


def unpack_header(buf: bytes) -> Header:
    if len(buf) != HEADER_SIZE:
        raise CameraError(f"frame header: got {len(buf)} bytes, expected {HEADER_SIZE}")
    magic, ver, cam, enc, flags, _res, seq, t, w, h, n = HEADER.unpack(buf)
    hd = Header(magic, ver, cam, enc, flags, seq, t, w, h, n)
    if magic not in (MAGIC_FRAME, MAGIC_ACK, MAGIC_END, MAGIC_VIEW):
        raise CameraError(f"frame header: bad magic {magic!r}")
    if ver != VERSION:
        raise CameraError(f"frame header: version {ver}, this stack speaks {VERSION}")
    if magic == MAGIC_FRAME and n:
        if enc not in _BYTES_PER_PIXEL:
            raise CameraError(f"frame header seq {seq}: unknown encoding {enc}")
        if cam not in (0, 1):
            raise CameraError(f"frame header seq {seq}: camera_id {cam} (expected 0 or 1)")
        if n != w * h * _BYTES_PER_PIXEL[enc]:
            raise CameraError(f"frame header seq {seq}: payload_len {n} != width*height*bpp ({w}x{h}, enc {enc})")
    return hd


def decode_payload(h: Header, payload: bytes) -> np.ndarray:
    if h.encoding == ENC_RGB8:
        return np.frombuffer(payload, dtype=np.uint8).reshape(h.height, h.width, 3).copy()
    return np.frombuffer(payload, dtype="<f4").reshape(h.height, h.width).astype(np.float32)


def encode_image(
    camera_id: int, encoding: int, seq: int, capture_time_ns: int, data: np.ndarray, last: bool
) -> bytes:
    """Header + payload of one image (the writer side; used by tests and replay tools)."""
    if encoding == ENC_RGB8:
        arr = np.ascontiguousarray(data, dtype=np.uint8)
        h, w = arr.shape[:2]
    else:
        arr = np.ascontiguousarray(data, dtype="<f4")
        h, w = arr.shape
    payload = arr.tobytes()
    hd = Header(MAGIC_FRAME, VERSION, camera_id, encoding, FLAG_LAST if last else 0, seq, capture_time_ns, w, h, len(payload))
    return pack_header(hd) + payload


def encode_ack(seq: int, capture_time_ns: int, answered: bool) -> bytes:
    return pack_header(
        Header(MAGIC_ACK, VERSION, 0, ACK_ANSWERED if answered else ACK_SKIPPED, 0, seq, capture_time_ns, 0, 0, 0)
    )


def encode_view(camera_id: int, kind: int, seq: int, capture_time_ns: int, data: np.ndarray) -> bytes:
    """Header + payload of one view image (H×W float32) of frame set ``seq``."""
    arr = np.ascontiguousarray(data, dtype="<f4")
    h, w = arr.shape
    payload = arr.tobytes()
    return pack_header(Header(MAGIC_VIEW, VERSION, camera_id, kind, 0, seq, capture_time_ns, w, h, len(payload))) + payload


def encode_end() -> bytes:
    return pack_header(Header(MAGIC_END, VERSION, 0, 0, FLAG_LAST, 0, 0, 0, 0, 0))
