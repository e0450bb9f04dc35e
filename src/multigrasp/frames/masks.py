"""Masks: the morphology and connected regions that object finding is built from (by
OpenCV, the results scipy.ndimage gives)."""

from __future__ import annotations

import cv2
import numpy as np

MIN_OBJECT_PX = 150  # smallest object region (pixels) recall accepts
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))  # 4-connectivity, as scipy's


def opened(mask: np.ndarray, iterations: int = 2) -> np.ndarray:
    """Binary opening with the 3 x 3 cross, ``iterations`` erosions then dilations, the
    outside of the frame empty (scipy.ndimage.binary_opening's result, by OpenCV)."""
    out = cv2.morphologyEx(
        mask.astype(np.uint8),
        cv2.MORPH_OPEN,
        _CROSS,
        iterations=iterations,
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.astype(bool)


def dilated(mask: np.ndarray, iterations: int = 2) -> np.ndarray:
    """Binary dilation with the 3 x 3 cross (scipy.ndimage.binary_dilation's result)."""
    out = cv2.dilate(
        mask.astype(np.uint8),
        _CROSS,
        iterations=iterations,
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.astype(bool)


def label4(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """4-connected regions of a mask: labels (H, W) int32, 0 = background, and their
    count (the regions scipy.ndimage.label finds)."""
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    return labels, n - 1


def region_stats(mask: np.ndarray):
    """4-connected regions with their statistics: (count, labels (H, W), stats (count + 1,
    5) left, top, width, height, area, centroids (count + 1, 2) as (u, v)); row 0 is the
    background."""
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    return n - 1, labels, stats, centroids


def holes(mask: np.ndarray) -> np.ndarray:
    """The holes of ``mask``: pixels outside it that cannot reach the frame's edge."""
    h, w = mask.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = mask
    flood = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(pad, flood, (0, 0), 2)
    return pad[1:-1, 1:-1] == 0
