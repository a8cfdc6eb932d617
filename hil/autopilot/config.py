"""Typed configuration of the autopilot emulator (pydantic, unknown keys rejected)."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator

from hil.autopilot.errors import AutopilotConfigError
from hil.autopilot.params import SPEC_BY_NAME
from vehicle.config import load_yaml_model


class LinkConfig(BaseModel):
    """One MAVLink/UDP link.

    PX4 SITL's defaults: the offboard/API link sends to 14540 from 14580; the GCS link
    sends to 14550 from 18570.  ``local_port`` 0 binds a free port (read it back from
    ``Autopilot.links[name].local_port``).  The link sends to the remote address until the
    first valid packet arrives; its sender becomes the partner, once, as PX4 does for UDP.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    local_host: str = "127.0.0.1"
    local_port: int = Field(default=0, ge=0, le=65535)
    remote_host: str = "127.0.0.1"
    remote_port: int = Field(ge=1, le=65535)
    # "onboard" uses PX4's MAVLINK_MODE_ONBOARD stream rates, "normal" PX4's GCS rates.
    mode: str = "onboard"
    # Rates (Hz) for this link only, over the mode's and AutopilotConfig.stream_rates_hz
    # (PX4: ``mavlink stream -r RATE -s NAME -u PORT`` in the startup script).
    stream_rates_hz: dict[str, float] = Field(default_factory=dict)

    @field_validator("mode")
    @classmethod
    def _mode_known(cls, v: str) -> str:
        if v not in ("onboard", "normal"):
            raise ValueError(f"link mode must be 'onboard' or 'normal', got {v!r}")
        return v


def default_links() -> list[LinkConfig]:
    """PX4 SITL's two links (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink), GCS link
    with the 50 Hz streams that script sets."""
    from hil.autopilot.telemetry import SITL_GCS_RATES_HZ

    return [
        LinkConfig(name="offboard", local_port=14580, remote_port=14540, mode="onboard"),
        LinkConfig(name="gcs", local_port=18570, remote_port=14550, mode="normal", stream_rates_hz=dict(SITL_GCS_RATES_HZ)),
    ]


class AutopilotConfig(BaseModel):
    """Everything an Autopilot needs besides the simulation and the seed."""

    model_config = ConfigDict(extra="forbid")

    params: dict[str, float] = Field(default_factory=dict)  # PX4 parameter overrides
    home_lat_deg: float = Field(default=47.397742, ge=-90.0, le=90.0)  # PX4 SITL's Zurich home
    home_lon_deg: float = Field(default=8.545594, ge=-180.0, le=180.0)
    home_alt_m: float = 488.0  # AMSL
    links: list[LinkConfig] = Field(default_factory=default_links)
    signing_key_hex: str | None = None  # 32-byte MAVLink 2 signing key, 64 hex digits
    tlog_path: Path | None = None
    system_id: int = Field(default=1, ge=1, le=255)
    component_id: int = Field(default=1, ge=1, le=255)
    boot_mode: str = "AUTO.LOITER"
    # Rates (Hz) overriding the PX4 defaults of a link's mode, by message name (0 disables).
    stream_rates_hz: dict[str, float] = Field(default_factory=dict)
    # Noise of the emulated heading sensor (the vehicle has no magnetometer), radians.
    heading_noise_rad: float = Field(default=0.01, ge=0.0)

    @field_validator("params")
    @classmethod
    def _params_known(cls, v: dict[str, float]) -> dict[str, float]:
        for name in v:
            if name not in SPEC_BY_NAME:
                raise ValueError(f"unknown PX4 parameter {name!r}")
        return v

    @field_validator("signing_key_hex")
    @classmethod
    def _key_ok(cls, v: str | None) -> str | None:
        if v is None:
            return v
        try:
            raw = bytes.fromhex(v)
        except ValueError as exc:
            raise ValueError(f"signing_key_hex is not hex: {exc}") from exc
        if len(raw) != 32:
            raise ValueError(f"signing_key_hex must be 32 bytes (64 hex digits), got {len(raw)}")
        return v

    @field_validator("links")
    @classmethod
    def _links_unique(cls, v: list[LinkConfig]) -> list[LinkConfig]:
        names = [link.name for link in v]
        if len(set(names)) != len(names):
            raise ValueError(f"link names must be unique, got {names}")
        return v

    @property
    def signing_key(self) -> bytes | None:
        return None if self.signing_key_hex is None else bytes.fromhex(self.signing_key_hex)

    @classmethod
    def from_yaml(cls, path: Path) -> AutopilotConfig:
        return load_yaml_model(cls, path, AutopilotConfigError)
