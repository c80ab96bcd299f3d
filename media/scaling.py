"""Camera images scaled for what shows them: a capture's previews (stereo_capture), a renderer's kept frames.

One rule, so that every preview and tile of one camera has the same size: scaled (cv2 INTER_AREA,
the aspect kept, the width rounded) to a height, never enlarged, never narrower than `min_width`.
"""
from __future__ import annotations

import cv2
import numpy as np


def at_most_height(img: np.ndarray, height: int, min_width: int = 1) -> np.ndarray:
    """`img` scaled down to `height` px (its own when it is no taller), its aspect kept."""
    if img.shape[0] <= height:
        return img
    width = max(min_width, round(img.shape[1] * height / img.shape[0]))
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
