"""Reading a frame-transport socket in tests: exactly n bytes, or fail."""

from __future__ import annotations

import socket


def read_exact(sock: socket.socket, n: int) -> bytes:
    """The next ``n`` bytes of ``sock``; an assertion error if it closes first."""
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        assert chunk, "closed early"
        buf += chunk
    return buf
