"""Flight recording (rosbag2/MCAP + JSONL sidecar) and reading records back."""

from hil.record.compare import CommandComparison, compare_commands
from hil.record.errors import RecordError
from hil.record.record import (
    Collision,
    CommandTrack,
    Event,
    FlightRecord,
    FrameSets,
    ValueSeries,
    iter_camera_frames,
    load_record,
    recorded_commands,
    resolve_bag,
)
from hil.record.recorder import FlightRecorder
from hil.record.salvage import recover_bag

__all__ = [
    "CommandComparison",
    "Collision",
    "CommandTrack",
    "Event",
    "FlightRecord",
    "FlightRecorder",
    "FrameSets",
    "RecordError",
    "ValueSeries",
    "compare_commands",
    "iter_camera_frames",
    "load_record",
    "recorded_commands",
    "recover_bag",
    "resolve_bag",
]
