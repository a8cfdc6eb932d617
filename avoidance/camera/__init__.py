"""Camera sources behind one interface: see ``avoidance.camera.base``."""

from avoidance.camera.base import CameraSource, FrameSet, Image, open_source

__all__ = ["CameraSource", "FrameSet", "Image", "open_source"]
