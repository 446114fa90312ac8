"""redtail's network input from a camera frame (``tensor_net.cpp`` ``preprocessImage``, redtail-spec 4.2).

In order: accept rgb8 / bgr8 / bgra8 only; convert to the network's channel order (``inp_fmt``: BGR for
TrailNet, RGB for YOLO); convert to float32 (values stay 0..255); ``cv::resize`` the whole frame to the
network's size with INTER_CUBIC (a = -0.75, replicated border, no antialias, may overshoot 0..255); HWC -> CHW.
The networks apply their own scale (and shift) as their first op.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import BadInputError

CHANNELS = {"rgb8": 3, "bgr8": 3, "bgra8": 4}
_CONVERSIONS = {
    "bgr": {"rgb8": cv2.COLOR_RGB2BGR, "bgr8": None, "bgra8": cv2.COLOR_BGRA2BGR},
    "rgb": {"rgb8": None, "bgr8": cv2.COLOR_BGR2RGB, "bgra8": cv2.COLOR_BGRA2RGB},
}


def network_input(image: np.ndarray, encoding: str, size: tuple[int, int], order: str) -> np.ndarray:
    """A uint8 HxWx3 (HxWx4 for bgra8) frame of any size -> float32 (3, H, W) in ``order`` ("bgr" or "rgb"),
    0..255 plus the bicubic overshoot; ``size`` is the network's (W, H)."""
    if encoding not in CHANNELS:
        raise BadInputError(f"unsupported image encoding {encoding!r}; redtail accepts {', '.join(CHANNELS)}")
    channels, conversion = CHANNELS[encoding], _CONVERSIONS[order][encoding]
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise BadInputError(f"a {encoding} frame must be a uint8 array, got "
                            f"{getattr(image, 'dtype', type(image).__name__)}")
    if image.ndim != 3 or image.shape[2] != channels or image.shape[0] < 1 or image.shape[1] < 1:
        raise BadInputError(f"a {encoding} frame must be HxWx{channels}, got shape {image.shape}")
    ordered = image if conversion is None else cv2.cvtColor(image, conversion)
    resized = cv2.resize(ordered.astype(np.float32), tuple(size), interpolation=cv2.INTER_CUBIC)
    return np.ascontiguousarray(resized.transpose(2, 0, 1))
