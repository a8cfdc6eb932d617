"""The HIL harness: PX4-like autopilot emulator, lockstep runner, scenarios, recording, campaigns."""

__version__ = "0.1.0"
