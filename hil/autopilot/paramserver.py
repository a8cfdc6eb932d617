"""The parameter protocol as PX4 serves it (src/modules/mavlink/mavlink_parameters.cpp,
``MavlinkParametersManager::handle_message`` and ``send``).

* PARAM_REQUEST_LIST: ``_HASH_CHECK`` first (PARAM_VALUE, index -1, UINT32 CRC of the
  names and values, so QGroundControl can use its cache), then every parameter.
* PARAM_REQUEST_READ by index or name; an unknown one is not answered.
* PARAM_SET: ``_HASH_CHECK`` stops a list (nothing is answered); an unknown name gives
  "[pm] unknown param: NAME" and a type mismatch "[pm] param types mismatch param: NAME",
  both without a PARAM_VALUE; otherwise the value is set (PX4 does not enforce the
  documented range) and answered with PARAM_VALUE.  The emulator still refuses a value
  that is not finite (STATUSTEXT, PARAM_VALUE with the unchanged value).
* Only for this system and this component or MAV_COMP_ID_ALL.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from hil.autopilot.errors import ParamError
from hil.autopilot.params import SPEC_BY_NAME, Params
from hil.autopilot.telemetry import param_from_wire, param_wire_value

M = mavlink
HASH_PARAM = "_HASH_CHECK"
EmitFn = Callable[[str, int], None]


class Sender(Protocol):
    def send(self, msg: MAVLink_message) -> None: ...


class ParamServer:
    def __init__(self, params: Params, system_id: int, component_id: int, emit: EmitFn,
                 counters: dict[str, int]) -> None:
        self.params = params
        self.system_id = system_id
        self.component_id = component_id
        self._emit = emit
        self._counters = counters

    def _for_us(self, msg: MAVLink_message) -> bool:
        ok = int(msg.target_system) == self.system_id and int(msg.target_component) in (
            self.component_id, M.MAV_COMP_ID_ALL)
        if not ok:
            self._counters["other_target"] += 1
        return ok

    def value_message(self, name: str, index: int | None = None) -> MAVLink_message:
        spec = SPEC_BY_NAME[name]
        idx = self.params.index(name) if index is None else index
        return M.MAVLink_param_value_message(
            name.encode(), param_wire_value(self.params[name], spec.type), spec.type, len(self.params), idx
        )

    def hash_value(self) -> int:
        """CRC32 over every parameter's name and value (PX4: ``param_hash_check``)."""
        crc = 0
        for name in self.params:
            crc = zlib.crc32(name.encode() + struct.pack("<f", float(self.params[name])), crc)
        return crc & 0xFFFFFFFF

    def hash_message(self) -> MAVLink_message:
        wire = struct.unpack("<f", struct.pack("<I", self.hash_value()))[0]
        return M.MAVLink_param_value_message(HASH_PARAM.encode(), wire, M.MAV_PARAM_TYPE_UINT32, len(self.params), 0xFFFF)  # index -1

    def handle(self, link: Sender, msg: MAVLink_message, mtype: str) -> None:
        if not self._for_us(msg):
            return
        if mtype == "PARAM_REQUEST_LIST":
            link.send(self.hash_message())
            for i, name in enumerate(self.params):
                link.send(self.value_message(name, i))
        elif mtype == "PARAM_REQUEST_READ":
            self._read(link, msg)
        elif mtype == "PARAM_SET":
            self._set(link, msg)

    def _read(self, link: Sender, msg: MAVLink_message) -> None:
        idx = int(msg.param_index)
        if idx >= 0:
            if idx >= len(self.params):
                self._counters["invalid_fields"] += 1
                return
            link.send(self.value_message(self.params.name_at(idx), idx))
            return
        name = param_name(msg.param_id)
        if name == HASH_PARAM:
            link.send(self.hash_message())
            return
        if name not in SPEC_BY_NAME:
            self._counters["invalid_fields"] += 1
            return
        link.send(self.value_message(name))

    def _set(self, link: Sender, msg: MAVLink_message) -> None:
        name = param_name(msg.param_id)
        if name == HASH_PARAM:
            return  # PX4: stop sending the list; the emulator has already sent it
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            self._counters["invalid_fields"] += 1
            self._emit(f"[pm] unknown param: {name}", M.MAV_SEVERITY_INFO)
            return
        if int(msg.param_type) != spec.type:
            self._counters["invalid_fields"] += 1
            self._emit(f"[pm] param types mismatch param: {name}", M.MAV_SEVERITY_CRITICAL)
            return
        try:
            value = param_from_wire(float(msg.param_value), int(msg.param_type))
            self.params.set(name, value, int(msg.param_type), check_range=False)
        except ParamError as exc:
            self._counters["invalid_fields"] += 1
            self._emit(f"Param set refused: {exc}", M.MAV_SEVERITY_WARNING)
        link.send(self.value_message(name))  # PX4 answers with the (possibly unchanged) value


def param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0][:16]
