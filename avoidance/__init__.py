"""Onboard wide-stereo obstacle-avoidance stack. Runs unmodified on the drone: imports nothing from hil/ or vehicle/."""

__version__ = "0.1.0"
