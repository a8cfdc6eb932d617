"""Reading what a killed flight left in its MCAP file, and rewriting it as a clean bag.

A flight whose harness is SIGKILLed leaves ``bag/bag.mcap`` without its summary section and
footer, and no ``metadata.yaml``: ROS 2 tools and rosbags refuse it. The recorder closes an
MCAP chunk and flushes the file at least once per second of sim time, so every chunk up to
about one second before the kill is complete on disk. Here we walk the top-level MCAP records
(opcode u8, length u64, body), keep the prefix of complete ones, stop at the first torn record,
and close that prefix with a DataEnd record and a footer that announces no summary section
(the MCAP spec allows this; readers then scan linearly). rosbags' own MCAP reader parses
the result; :func:`recover_bag` rewrites the messages into a fresh, indexed rosbag2 that ROS 2
tools and Foxglove read.

The non-image data does not depend on this: the recorder also appends every non-image sample
to ``flight.jsonl`` line by line, and ``load_record`` uses it for a killed flight.
"""

from __future__ import annotations

import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.storage_mcap import McapReader

from hil.record.errors import RecordError
from hil.record.topics import TYPESTORE

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_DATA_END = 0x0F
_KEEP = {0x01, 0x03, 0x04, 0x05, 0x06, 0x07, 0x09, 0x0C}


@dataclass(frozen=True)
class RawMessage:
    """One serialized message: topic, ROS type name, bag time (ns) and CDR bytes."""

    topic: str
    msgtype: str
    msgdef: str
    t_ns: int
    data: bytes


def complete_prefix(data: bytes) -> int:
    """Length of the prefix of an MCAP file made of whole data-section records."""
    if not data.startswith(MAGIC):
        raise RecordError("not an MCAP file (bad magic)")
    pos = len(MAGIC)
    end = pos
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        nxt = pos + 9 + length
        if nxt > len(data) or op in (OP_DATA_END, OP_FOOTER) or op not in _KEEP:
            break
        pos = nxt
        end = pos
    return end


def salvage_messages(mcap_path: Path) -> list[RawMessage]:
    """Every whole message of a (possibly torn) MCAP file, sorted by bag time (stable)."""
    try:
        data = Path(mcap_path).read_bytes()
    except OSError as err:
        raise RecordError(f"cannot read {mcap_path}: {err}") from err
    end = complete_prefix(data)
    if end <= len(MAGIC):
        raise RecordError(f"{mcap_path} holds no complete MCAP record")
    closed = (
        data[:end]
        + bytes([OP_DATA_END])
        + struct.pack("<QI", 4, 0)
        + bytes([OP_FOOTER])
        + struct.pack("<QQQI", 20, 0, 0, 0)
        + MAGIC
    )
    with tempfile.TemporaryDirectory(prefix="hil-salvage-") as tmp:
        path = Path(tmp) / "salvaged.mcap"
        path.write_bytes(closed)
        reader = McapReader(path)
        try:
            reader.open()
            conns = {c.id: c for c in reader.connections}
            out = [
                RawMessage(c.topic, c.msgtype, c.msgdef.data, t, bytes(raw))
                for c, t, raw in reader.messages_scan(list(conns.values()))
            ]
            reader.close()
        except (ReaderError, ValueError, struct.error) as err:
            raise RecordError(f"cannot salvage {mcap_path}: {err}") from err
    out.sort(key=lambda m: m.t_ns)
    return out


def find_mcap(bag_dir: Path) -> Path:
    files = sorted(Path(bag_dir).glob("*.mcap"))
    if not files:
        raise RecordError(f"no .mcap file in {bag_dir}")
    return files[0]


def recover_bag(bag_dir: Path, out_dir: Path | None = None) -> Path:
    """Rewrite what a torn bag holds into a complete rosbag2 (default ``<bag_dir>_recovered``).

    Returns the path of the bag ROS 2 tools can read: ``bag_dir`` itself when it is already
    complete (it has its ``metadata.yaml``).
    """
    bag_dir = Path(bag_dir)
    if (bag_dir / "metadata.yaml").exists():
        return bag_dir
    msgs = salvage_messages(find_mcap(bag_dir))
    dst = Path(out_dir) if out_dir is not None else bag_dir.with_name(bag_dir.name + "_recovered")
    if dst.exists():
        raise RecordError(f"{dst} exists already; remove it to recover {bag_dir} again")
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.set_custom_data("hil_recovered_from", str(bag_dir))
    with writer:
        conns = {}
        for m in msgs:
            key = (m.topic, m.msgtype)
            if key not in conns:
                if m.msgtype in TYPESTORE.types:
                    conns[key] = writer.add_connection(m.topic, m.msgtype, typestore=TYPESTORE)
                else:  # a foreign type: keep its definition as found in the file
                    conns[key] = writer.add_connection(
                        m.topic, m.msgtype, msgdef=m.msgdef, rihs01="RIHS01_" + "0" * 64
                    )
            writer.write(conns[key], m.t_ns, m.data)
    return dst
