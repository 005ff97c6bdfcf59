"""Color segmentation: HSV thresholds from the color dictionary -> one blob per connected region.

Pure functions of the image and the config; no Zenoh, no robot model.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from schemas.perception import ColorClass, ColorDictionary

DEFAULT_COLORS = Path(__file__).with_name("colors.yaml")


def load_color_dictionary(path: str | Path | None = None) -> ColorDictionary:
    """The color dictionary from `path`, else the packaged `colors.yaml`."""
    return ColorDictionary.model_validate(yaml.safe_load(Path(path or DEFAULT_COLORS).read_text()))


@dataclass(frozen=True)
class Blob:
    """One connected region of one class. `mask` is the region and `interior` the region shrunk away
    from its edges (where depth may belong to what is behind), both boolean over `bbox` (x, y, w, h)."""

    cls: str
    centroid: tuple[float, float]
    area: int
    bbox: tuple[int, int, int, int]
    mask: np.ndarray
    interior: np.ndarray

    @property
    def rectangularity(self) -> float:
        """Area over bounding-box area: 1 for an upright book face, less for merged or clipped shapes."""
        _, _, w, h = self.bbox
        return self.area / float(w * h)

    def values(self, image: np.ndarray, interior: bool = False) -> np.ndarray:
        x, y, w, h = self.bbox
        return image[y : y + h, x : x + w][self.interior if interior else self.mask]


@dataclass(frozen=True)
class Segmentation:
    blobs: list[Blob]
    masks: dict[str, np.ndarray]  # class -> cleaned binary mask (uint8 0/255), for display and occupancy checks

    def union_mask(self) -> np.ndarray:
        return functools.reduce(np.bitwise_or, self.masks.values())

    def label_image(self) -> np.ndarray:
        """uint8 image: 0 where no class, i + 1 where the i-th class of `masks` (dictionary order)."""
        labels = np.zeros(next(iter(self.masks.values())).shape, np.uint8)
        for i, mask in enumerate(self.masks.values()):
            labels[mask > 0] = i + 1
        return labels


@functools.cache
def _ellipse(size: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def class_mask(hsv: np.ndarray, color: ColorClass) -> np.ndarray:
    """Union of the class's inRange masks (uint8 0/255)."""
    mask = cv2.inRange(hsv, color.ranges[0].lower, color.ranges[0].upper)
    for extra in color.ranges[1:]:
        mask |= cv2.inRange(hsv, extra.lower, extra.upper)
    return mask


def clean_mask(mask: np.ndarray, colors: ColorDictionary) -> np.ndarray:
    """Opening removes specks, closing then fills pinholes and thin gaps inside a face."""
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _ellipse(colors.opening_kernel))
    return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _ellipse(colors.closing_kernel))


def blobs_of_mask(mask: np.ndarray, cls: str, colors: ColorDictionary) -> list[Blob]:
    # Labelling only the box around the mask's pixels is ten times faster than the whole image.
    x0, y0, w0, h0 = cv2.boundingRect(mask)
    if w0 == 0:
        return []
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask[y0 : y0 + h0, x0 : x0 + w0], connectivity=8)
    blobs = []
    erode = _ellipse(colors.interior_erosion)
    for label in range(1, count):  # 0 is the background
        x, y, w, h, area = (int(v) for v in stats[label])
        if area < colors.min_blob_area:
            continue
        own = labels[y : y + h, x : x + w] == label
        interior = cv2.erode(own.view(np.uint8), erode, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        if not interior.any():  # too thin to have an interior: fall back to the whole blob
            interior = own
        u, v = centroids[label]
        blobs.append(
            Blob(
                cls=cls,
                centroid=(float(u) + x0, float(v) + y0),
                area=area,
                bbox=(x + x0, y + y0, w, h),
                mask=own,
                interior=interior,
            )
        )
    return blobs


def segment(rgb: np.ndarray, colors: ColorDictionary) -> Segmentation:
    """All blobs of all classes in an RGB image (H x W x 3 uint8), largest first."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an H x W x 3 uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    masks, blobs = {}, []
    for cls, color in colors.classes.items():
        masks[cls] = clean_mask(class_mask(hsv, color), colors)
        blobs.extend(blobs_of_mask(masks[cls], cls, colors))
    blobs.sort(key=lambda b: -b.area)
    return Segmentation(blobs=blobs, masks=masks)
