"""A frame as an operator looks at it: the colour image with what perception found drawn on it.

Pure functions (no bus): `draw_detections` outlines each class's segmented regions in the class's
display colour, marks each detection's centre with a cross and writes its class and confidence (and
"lying" for a knocked-over book) beside it; `encode_jpeg` makes the bytes the console shows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from schemas.perception import ColorDictionary, Detection

OUTLINE_PX = 2
CROSS_PX = 9  # half the length of a centre's cross
JPEG_QUALITY = 85
UNKNOWN_BGR = (0, 215, 255)  # a class the dictionary has no display colour for: amber
FONT = cv2.FONT_HERSHEY_SIMPLEX


def class_bgr(colors: ColorDictionary, cls: str) -> tuple[int, int, int]:
    known = colors.classes.get(cls)
    return tuple(known.display_bgr) if known is not None else UNKNOWN_BGR


def draw_detections(
    rgb: np.ndarray, masks: Mapping[str, np.ndarray], detections: Sequence[Detection], colors: ColorDictionary
) -> np.ndarray:
    """A BGR copy of `rgb` (height x width x 3, uint8) with each class's mask outlined and every detection
    marked and labelled. `masks`: class -> binary mask of the frame's size, as segmentation made it."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an RGB uint8 image, got shape {rgb.shape} of {rgb.dtype}")
    height, width = rgb.shape[:2]
    image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for cls, mask in masks.items():
        if mask.shape != (height, width):
            raise ValueError(f"the {cls} mask is {mask.shape}, the image {(height, width)}")
        contours, _ = cv2.findContours((mask > 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(image, contours, -1, class_bgr(colors, cls), OUTLINE_PX, cv2.LINE_AA)
    for detection in detections:
        u, v = (int(round(c)) for c in detection.pixel)
        if not (0 <= u < width and 0 <= v < height):
            continue  # a split blob's projected centre can fall outside the frame: nothing to point at
        bgr = class_bgr(colors, detection.cls)
        # white under the class colour, so a mark reads on a book of its own colour
        cv2.drawMarker(image, (u, v), (255, 255, 255), cv2.MARKER_CROSS, 2 * CROSS_PX, 4)
        cv2.drawMarker(image, (u, v), bgr, cv2.MARKER_CROSS, 2 * CROSS_PX, 2)
        label = f"{detection.cls} {detection.confidence:.0%}" + (" lying" if detection.pose == "lying" else "")
        at = (min(u + CROSS_PX + 3, width - 1), max(v - CROSS_PX, 12))
        cv2.putText(image, label, at, FONT, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, label, at, FONT, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return image


def encode_jpeg(bgr: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    ok, encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError(f"OpenCV could not encode a {bgr.shape} image as JPEG")
    return encoded.tobytes()
