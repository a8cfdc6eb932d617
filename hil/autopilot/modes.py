"""PX4's flight modes and their MAVLink ``custom_mode`` encoding.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main_mode << 16 | sub_mode << 24``
(``src/modules/commander/px4_custom_mode.h``).  DO_SET_MODE carries the same numbers
unpacked: param1 base mode (with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2 main mode,
param3 sub mode.
"""

from __future__ import annotations

from enum import IntEnum


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9


# Mode names as the emulator reports them (QGroundControl's spelling of PX4's modes).
MODE_IDS: dict[str, tuple[int, int]] = {
    "MANUAL": (MainMode.MANUAL, 0),
    "ALTCTL": (MainMode.ALTCTL, 0),
    "POSCTL": (MainMode.POSCTL, 0),
    "ACRO": (MainMode.ACRO, 0),
    "OFFBOARD": (MainMode.OFFBOARD, 0),
    "STABILIZED": (MainMode.STABILIZED, 0),
    "RATTITUDE": (MainMode.RATTITUDE, 0),
    "AUTO.READY": (MainMode.AUTO, AutoSubMode.READY),
    "AUTO.TAKEOFF": (MainMode.AUTO, AutoSubMode.TAKEOFF),
    "AUTO.LOITER": (MainMode.AUTO, AutoSubMode.LOITER),
    "AUTO.MISSION": (MainMode.AUTO, AutoSubMode.MISSION),
    "AUTO.RTL": (MainMode.AUTO, AutoSubMode.RTL),
    "AUTO.LAND": (MainMode.AUTO, AutoSubMode.LAND),
    "AUTO.RTGS": (MainMode.AUTO, AutoSubMode.RTGS),
    "AUTO.FOLLOW_TARGET": (MainMode.AUTO, AutoSubMode.FOLLOW_TARGET),
    "AUTO.PRECLAND": (MainMode.AUTO, AutoSubMode.PRECLAND),
}

# Modes the emulator can fly.  The manual ones (POSCTL and ALTCTL included) need manual
# control input (PX4: mode_req_manual_control), and the emulator has no RC, so PX4 refuses
# them (TEMPORARILY_REJECTED); so does the emulator.
FLYABLE_MODES: frozenset[str] = frozenset(
    {"OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.LAND", "AUTO.RTL"}
)


def encode_custom_mode(name: str) -> int:
    """PX4 custom_mode of a mode name, e.g. ``"AUTO.LOITER"`` -> ``3 << 24 | 4 << 16``."""
    main, sub = MODE_IDS[name]
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(custom_mode: int) -> str | None:
    """Mode name of a PX4 custom_mode, or None when it names no PX4 mode."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    return mode_from_ids(main, sub)


def mode_from_base_mode(base_mode: int) -> str | None:
    """PX4's mapping of a DO_SET_MODE without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    (Commander::handle_command, VEHICLE_CMD_DO_SET_MODE "use base mode"); None: no change."""
    if base_mode & 4:  # MAV_MODE_FLAG_AUTO_ENABLED
        return "AUTO.MISSION"
    if base_mode & 64:  # MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if base_mode & 8:  # MAV_MODE_FLAG_GUIDED_ENABLED
            return "POSCTL"
        if base_mode & 16:  # MAV_MODE_FLAG_STABILIZE_ENABLED
            return "STABILIZED"
        return "MANUAL"
    return None


# AUTO sub-modes DO_SET_MODE accepts (Commander::handle_command): READY and RTGS are refused
# ("Unsupported auto mode"); sub-mode 0 means MISSION.
SET_MODE_AUTO_SUBS = frozenset(
    {AutoSubMode.TAKEOFF, AutoSubMode.LOITER, AutoSubMode.MISSION, AutoSubMode.RTL, AutoSubMode.LAND,
     AutoSubMode.FOLLOW_TARGET, AutoSubMode.PRECLAND}
)


def mode_from_ids(main: int, sub: int) -> str | None:
    """Mode name of (main, sub) as carried by DO_SET_MODE; sub is ignored for non-AUTO modes."""
    if main == MainMode.AUTO:
        for name, ids in MODE_IDS.items():
            if ids == (main, sub):
                return name
        return None
    for name, (m, _s) in MODE_IDS.items():
        if m == main and m != MainMode.AUTO:
            return name
    return None
