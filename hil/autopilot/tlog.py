"""MAVProxy/QGroundControl-style .tlog files.

Each record is an 8-byte big-endian timestamp in microseconds (here: sim time) followed
by the raw bytes of one MAVLink packet, sent or received.  Records are flushed to the OS
at least every ``flush_every`` records and on close, so the file stays readable (up to
the last flushed record) if the process dies.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from hil.autopilot.errors import TlogError

_TS = struct.Struct(">Q")


class TlogWriter:
    def __init__(self, path: Path, flush_every: int = 64) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise TlogError(f"cannot open tlog {self.path}: {exc}") from exc
        self._flush_every = max(1, flush_every)
        self._pending = 0
        self.records = 0

    def write(self, time_ns: int, packet: bytes) -> None:
        if self._f is None:
            raise TlogError(f"tlog {self.path} is closed")
        self._f.write(_TS.pack(max(0, time_ns) // 1000) + bytes(packet))
        self.records += 1
        self._pending += 1
        if self._pending >= self._flush_every:
            self._f.flush()
            self._pending = 0

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()
            self._pending = 0

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            self._f.close()
            self._f = None


def read_tlog(path: Path) -> Iterator[tuple[int, bytes]]:
    """(timestamp_us, packet bytes) for each whole record; stops at a truncated tail."""
    data = Path(path).read_bytes()
    i = 0
    n = len(data)
    while i + 8 + 3 <= n:
        (ts,) = _TS.unpack_from(data, i)
        j = i + 8
        magic = data[j]
        if magic == 0xFD:
            if j + 3 > n:
                return
            plen = data[j + 1]
            signed = bool(data[j + 2] & 0x01)
            total = 10 + plen + 2 + (13 if signed else 0)
        elif magic == 0xFE:
            total = 6 + data[j + 1] + 2
        else:
            raise TlogError(f"{path}: bad MAVLink magic 0x{magic:02x} at byte {j}")
        if j + total > n:
            return
        yield ts, data[j : j + total]
        i = j + total
