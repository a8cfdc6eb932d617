import socket

import numpy as np
import pytest
from hil_socket_read import read_exact
from hypothesis import given, settings
from hypothesis import strategies as st

from hil import frames_server as fs
from hil.errors import FrameTransportError


def _read_set(sock: socket.socket):
    images = []
    while True:
        magic, _v, cam, enc, flags, seq, t_ns, w, h, n = fs.unpack_header(read_exact(sock, fs.HEADER_SIZE))
        assert magic == fs.MAGIC_FRAME
        payload = read_exact(sock, n)
        images.append((cam, enc, seq, t_ns, w, h, payload))
        if flags & fs.FLAG_LAST:
            return images


def test_frame_set_round_trip_and_ack():
    with fs.FrameServer() as server:
        client = socket.create_connection(("127.0.0.1", server.port))
        server.wait_for_client(5.0)
        rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
        depth = np.full((4, 6), 2.5, dtype=np.float32)
        server.send_frame_set(
            7, 123_000_000, [fs.Image(0, fs.ENC_RGB8, rgb), fs.Image(1, fs.ENC_DEPTH32F, depth)]
        )
        got = _read_set(client)
        assert [g[:6] for g in got] == [(0, 0, 7, 123_000_000, 6, 4), (1, 1, 7, 123_000_000, 6, 4)]
        assert np.array_equal(np.frombuffer(got[0][6], np.uint8).reshape(4, 6, 3), rgb)
        assert np.array_equal(np.frombuffer(got[1][6], np.float32).reshape(4, 6), depth)
        assert server.poll_ack() is None
        client.sendall(fs.pack_header(fs.MAGIC_ACK, seq=7, capture_time_ns=123_000_000, encoding=fs.ACK_SKIPPED))
        ack = server.wait_ack(5.0)
        assert ack == fs.Ack(7, 123_000_000, fs.ACK_SKIPPED) and not ack.answered
        client.close()


def test_empty_set_is_a_single_flagged_header():
    with fs.FrameServer() as server:
        client = socket.create_connection(("127.0.0.1", server.port))
        server.wait_for_client(5.0)
        server.send_frame_set(3, 5, [])
        (img,) = _read_set(client)
        assert img[0] == 255 and img[2] == 3 and img[6] == b""
        client.close()


def test_wrong_dtype_is_refused_by_name():
    with pytest.raises(FrameTransportError, match="uint8"):
        fs.encode_image(fs.Image(0, fs.ENC_RGB8, np.zeros((2, 2, 3), np.float32)))


def test_closed_connection_while_waiting_is_reported():
    with fs.FrameServer() as server:
        client = socket.create_connection(("127.0.0.1", server.port))
        server.wait_for_client(5.0)
        client.close()
        with pytest.raises(FrameTransportError, match="closed"):
            server.wait_ack(2.0)


def test_no_client_times_out_with_url():
    with fs.FrameServer() as server, pytest.raises(FrameTransportError, match=str(server.port)):
        server.wait_for_client(0.2)


_MAGICS = tuple(getattr(fs, n) for n in dir(fs) if n.startswith("MAGIC_"))
# random bytes, and random bytes behind a valid magic and version (else almost nothing is accepted)
_headers = st.one_of(
    st.binary(min_size=fs.HEADER_SIZE, max_size=fs.HEADER_SIZE),
    st.builds(lambda m, v, rest: m + v.to_bytes(2, "little") + rest, st.sampled_from(_MAGICS),
              st.sampled_from([fs.VERSION, fs.VERSION + 1]),
              st.binary(min_size=fs.HEADER_SIZE - 6, max_size=fs.HEADER_SIZE - 6)),
)


@settings(max_examples=100, deadline=None)
@given(_headers)
def test_garbage_header_never_crashes_beyond_transport_error(buf):
    valid = buf[:4] in _MAGICS and int.from_bytes(buf[4:6], "little") == fs.VERSION
    try:
        magic, version, cam, enc, flags, seq, t_ns, w, h, n = fs.unpack_header(buf)
    except FrameTransportError:
        assert not valid
        return
    assert valid
    repacked = fs.pack_header(magic, camera_id=cam, encoding=enc, flags=flags, seq=seq, capture_time_ns=t_ns,
                              width=w, height=h, payload_len=n)
    assert repacked == buf[:10] + bytes(2) + buf[12:]  # every field read back as sent (reserved is 0)
