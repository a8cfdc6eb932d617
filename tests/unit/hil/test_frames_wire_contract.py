"""Contract of the frame transport between its two definitions.

hil/frames_server.py (the harness's writer) and avoidance/camera/wire.py (the stack's reader)
each define the wire format, because neither package may import the other. These tests hold
them to the same bytes: every header field and every encoding, from each side to the other,
byte for byte, and once end to end through the real sockets (FrameServer <-> TcpFrameSource).
"""

from __future__ import annotations

import socket

import numpy as np
import pytest
from hil_socket_read import read_exact

from avoidance.camera import wire
from avoidance.camera.tcp import TcpFrameSource
from avoidance.errors import StreamEndedError
from hil import frames_server as fs


def _images(seed: int, h: int = 5, w: int = 7) -> list[fs.Image]:
    """Left/right rgb and depth, depth with the values a float encoding can get wrong."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.05, 60.0, (h, w)).astype(np.float32)
    depth.flat[:5] = [0.0, -0.0, np.inf, np.nan, np.finfo(np.float32).tiny]
    return [
        fs.Image(fs.CAM_LEFT, fs.ENC_RGB8, rng.integers(0, 256, (h, w, 3), dtype=np.uint8)),
        fs.Image(fs.CAM_RIGHT, fs.ENC_RGB8, rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
                 capture_time_ns=2**62 + 3),  # a skewed camera carries its own capture time
        fs.Image(fs.CAM_LEFT, fs.ENC_DEPTH32F, depth),
        fs.Image(fs.CAM_RIGHT, fs.ENC_DEPTH32F, depth[::-1].copy()),
    ]


@pytest.fixture
def pair():
    """A FrameServer and the raw client socket connected to it."""
    with fs.FrameServer() as server:
        client = socket.create_connection(("127.0.0.1", server.port))
        server.wait_for_client(5.0)
        try:
            yield server, client
        finally:
            client.close()


def _named(module: object, prefix: str) -> dict[str, object]:
    return {n: getattr(module, n) for n in dir(module) if n.startswith(prefix)}


@pytest.mark.parametrize("prefix", ["MAGIC_", "ENC_", "FLAG_", "ACK_", "VIEW_"])
def test_both_sides_define_the_same_constants(prefix: str) -> None:
    # every message kind, encoding, flag and status is defined on both sides, with one value
    assert _named(fs, prefix) == _named(wire, prefix)


def test_both_sides_define_the_same_header() -> None:
    assert wire.HEADER.format == fs.HEADER
    assert fs.HEADER_SIZE == wire.HEADER_SIZE == 40
    assert fs.VERSION == wire.VERSION


@pytest.mark.parametrize("n_images", [1, 2, 4])
def test_harness_frame_set_is_the_stack_encoders_bytes(pair, n_images: int) -> None:
    server, client = pair
    seq, t_ns = 2**40 + 17, 987_654_321_012
    images = _images(n_images)[:n_images]
    server.send_frame_set(seq, t_ns, images)
    sent = read_exact(client, server.bytes_sent)
    expected = b"".join(
        wire.encode_image(img.camera_id, img.encoding, seq, img.capture_time_ns or t_ns, img.data,
                          last=i == len(images) - 1)
        for i, img in enumerate(images)
    )
    assert sent == expected
    # and the stack reads every field and pixel back exactly
    off = 0
    for i, img in enumerate(images):
        hd = wire.unpack_header(sent[off : off + wire.HEADER_SIZE])
        assert (hd.magic, hd.version, hd.camera_id, hd.encoding, hd.seq) == (
            wire.MAGIC_FRAME, wire.VERSION, img.camera_id, img.encoding, seq)
        assert hd.capture_time_ns == (img.capture_time_ns or t_ns)
        assert (hd.width, hd.height, hd.last) == (img.data.shape[1], img.data.shape[0], i == len(images) - 1)
        got = wire.decode_payload(hd, sent[off + wire.HEADER_SIZE : off + wire.HEADER_SIZE + hd.payload_len])
        assert got.dtype == img.data.dtype and got.shape == img.data.shape
        assert got.tobytes() == img.data.tobytes()
        off += wire.HEADER_SIZE + hd.payload_len
    assert off == len(sent)


def test_stack_encoded_images_read_back_by_the_harness() -> None:
    for img in _images(3):
        buf = wire.encode_image(img.camera_id, img.encoding, 9, 11, img.data, last=True)
        magic, ver, cam, enc, flags, seq, t_ns, w, h, n = fs.unpack_header(buf[: fs.HEADER_SIZE])
        assert (magic, ver, cam, enc, flags, seq, t_ns) == (fs.MAGIC_FRAME, fs.VERSION, img.camera_id,
                                                           img.encoding, fs.FLAG_LAST, 9, 11)
        fw, fh, payload = fs.encode_image(img)
        assert (w, h, n) == (fw, fh, len(payload)) and buf[fs.HEADER_SIZE :] == payload


def test_image_less_set_and_end_of_stream(pair) -> None:
    server, client = pair
    server.send_frame_set(5, 77, [])
    hd = wire.unpack_header(read_exact(client, wire.HEADER_SIZE))
    assert (hd.magic, hd.seq, hd.capture_time_ns, hd.payload_len, hd.last) == (wire.MAGIC_FRAME, 5, 77, 0, True)
    server.send_end()
    assert read_exact(client, wire.HEADER_SIZE) == wire.encode_end()


@pytest.mark.parametrize("answered", [True, False])
def test_stack_ack_is_the_harness_header_and_reads_back(pair, answered: bool) -> None:
    server, client = pair
    status = fs.ACK_ANSWERED if answered else fs.ACK_SKIPPED
    ack = wire.encode_ack(2**50 + 1, 123_456_789, answered)
    assert ack == fs.pack_header(fs.MAGIC_ACK, seq=2**50 + 1, capture_time_ns=123_456_789, encoding=status)
    client.sendall(ack)
    assert server.wait_ack(5.0) == fs.Ack(2**50 + 1, 123_456_789, status)


def test_end_to_end_through_the_stack_reader() -> None:
    images = _images(4)
    with fs.FrameServer() as server:
        src = TcpFrameSource("127.0.0.1", server.port, connect_timeout_s=5.0)
        try:
            server.wait_for_client(5.0)
            server.send_frame_set(1, 1_000, images)
            got = src.read(5.0)
            assert got is not None and got.seq == 1
            for img in images:
                side = got.rgb if img.encoding == fs.ENC_RGB8 else got.depth
                mine = side[img.camera_id]
                assert mine.capture_time_ns == (img.capture_time_ns or 1_000)
                assert mine.data.tobytes() == img.data.tobytes()
            src.ack(got, answered=True)
            assert server.wait_ack(5.0) == fs.Ack(1, got.capture_time_ns, fs.ACK_ANSWERED)
            server.send_frame_set(2, 2_000, [])
            marker = src.read(5.0)
            assert marker is not None and marker.marker_time_ns == 2_000 and not marker.rgb
            src.ack(marker, answered=False)
            assert server.wait_ack(5.0) == fs.Ack(2, 2_000, fs.ACK_SKIPPED)
            server.send_end()
            with pytest.raises(StreamEndedError):
                src.read(5.0)
        finally:
            src.close()


def test_stack_views_read_back_by_the_harness(pair) -> None:
    server, client = pair
    got: list[fs.View] = []
    server.on_view = got.append
    rng = np.random.default_rng(5)
    views = [(cam, kind, rng.normal(size=(3, 4)).astype(np.float32))
             for cam in (fs.CAM_LEFT, fs.CAM_RIGHT) for kind in (fs.VIEW_DEPTH, fs.VIEW_WEIGHTS)]
    views[0][2].flat[:3] = [np.nan, np.inf, -0.0]
    # the harness asks for the view on every image of a set while on_view is set
    server.send_frame_set(4, 40, _images(6)[:2])
    sent = read_exact(client, server.bytes_sent)
    hd = wire.unpack_header(sent[: wire.HEADER_SIZE])
    assert hd.flags & wire.FLAG_WANT_VIEW and not hd.last
    client.sendall(b"".join(wire.encode_view(cam, kind, 4, 40, data) for cam, kind, data in views)
                   + wire.encode_ack(4, 40, answered=True))
    assert server.wait_ack(5.0) == fs.Ack(4, 40, fs.ACK_ANSWERED)
    assert [(v.seq, v.capture_time_ns, v.camera_id, v.kind) for v in got] == [(4, 40, c, k) for c, k, _ in views]
    assert all(v.data.dtype == np.float32 and v.data.tobytes() == d.tobytes()
               for v, (_c, _k, d) in zip(got, views, strict=True))
