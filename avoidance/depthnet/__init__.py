"""Fast monocular depth network of the paper (§III-A): ConvNeXt V2 encoder, LWA decoder, PPM head,
scaling block; the scale-invariant loss; Table II metrics; and the onboard inference wrapper.

Flies on the drone: imports nothing from hil/, vehicle/ or depthtrain/.
"""

from avoidance.depthnet.errors import DepthNetError, InputImageError, WeightsError
from avoidance.depthnet.loss import silog_loss
from avoidance.depthnet.metrics import DepthMetrics, depth_metrics
from avoidance.depthnet.model import DepthNet, DepthNetConfig, preset_config

__all__ = [
    "DepthMetrics",
    "DepthNet",
    "DepthNetConfig",
    "DepthNetError",
    "InputImageError",
    "WeightsError",
    "depth_metrics",
    "preset_config",
    "silog_loss",
]
