"""Image grids and PNG files: tiles of rasters or renders with labels, written atomically.

save_png("examples.png", image_grid(images, cols=7, labels=labels))
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from sapi_sumo.io import atomic_write_bytes
from sapi_sumo.viz.axes import (
    fit_text,
    put_text,
    text_size,
)

# ---------------------------------------------------------------------------------------------
# Image grid


def _to_bgr(image: np.ndarray, index: int) -> np.ndarray:
    """A (H, W), (H, W, 1) or (H, W, 3) uint8 or bool image as (H, W, 3) uint8 BGR."""
    array = np.asarray(image)
    if array.dtype == bool:
        array = array.astype(np.uint8) * 255
    if array.dtype != np.uint8:
        raise ValueError(f"image {index}: dtype {array.dtype}, expected uint8 or bool")
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim == 2:
        return cv2.cvtColor(array, cv2.COLOR_GRAY2BGR)
    if array.ndim == 3 and array.shape[2] == 3:
        return array
    raise ValueError(f"image {index}: shape {array.shape}, expected (H, W), (H, W, 1) or (H, W, 3)")


def image_grid(
    images: Sequence[np.ndarray],
    cols: int,
    labels: Sequence[str] | None = None,
    pad: int = 4,
    *,
    cell_size: tuple[int, int] | None = None,
    label_scale: float = 0.45,
) -> np.ndarray:
    """Tile images row by row on a white background, each with an optional label below.

    Each image is scaled to fit its cell keeping its aspect ratio (nearest neighbour when
    enlarging, so raster pixels stay crisp; area averaging when shrinking) and centred.

    Layout: n = len(images), c = min(cols, n) columns, r = ceil(n / c) rows, cell (ch, cw),
    label strip height lh (0 without labels). The result has shape
    (r * (ch + lh) + (r + 1) * pad, c * cw + (c + 1) * pad, 3).

    Args:
        images: (H, W) grey, (H, W, 1) or (H, W, 3) BGR images, uint8 (or bool: 0 / 255).
        cols: maximum number of columns, >= 1.
        labels: one text per image, or None.
        pad: gap between and around cells, pixels.
        cell_size: (height, width) of a cell, pixels; default the largest image's size.
        label_scale: font scale of the labels.

    Returns:
        BGR uint8 image of the shape above.
    """
    if not images:
        raise ValueError("image_grid needs at least one image")
    if cols < 1:
        raise ValueError(f"cols must be >= 1, got {cols}")
    if labels is not None and len(labels) != len(images):
        raise ValueError(f"{len(labels)} labels for {len(images)} images")
    if pad < 0:
        raise ValueError(f"pad must be >= 0, got {pad}")
    tiles = [_to_bgr(image, index) for index, image in enumerate(images)]
    if cell_size is None:
        cell_size = (max(t.shape[0] for t in tiles), max(t.shape[1] for t in tiles))
    cell_h, cell_w = cell_size
    if cell_h < 1 or cell_w < 1:
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    num_cols = min(cols, len(tiles))
    num_rows = math.ceil(len(tiles) / num_cols)
    _, text_h, text_d = text_size("Ag", label_scale, 1)
    label_h = text_h + text_d + 6 if labels is not None else 0

    grid = np.full(
        (
            num_rows * (cell_h + label_h) + (num_rows + 1) * pad,
            num_cols * cell_w + (num_cols + 1) * pad,
            3,
        ),
        255,
        np.uint8,
    )
    for index, tile in enumerate(tiles):
        row, col = divmod(index, num_cols)
        top = pad + row * (cell_h + label_h + pad)
        left = pad + col * (cell_w + pad)
        factor = min(cell_h / tile.shape[0], cell_w / tile.shape[1])
        new_h = max(1, min(cell_h, int(round(tile.shape[0] * factor))))
        new_w = max(1, min(cell_w, int(round(tile.shape[1] * factor))))
        interpolation = cv2.INTER_NEAREST if factor >= 1 else cv2.INTER_AREA
        fitted = cv2.resize(tile, (new_w, new_h), interpolation=interpolation)
        y0, x0 = top + (cell_h - new_h) // 2, left + (cell_w - new_w) // 2
        grid[y0 : y0 + new_h, x0 : x0 + new_w] = fitted
        if labels is not None:
            text, text_scale = fit_text(str(labels[index]), cell_w, label_scale, 1)
            put_text(
                grid,
                text,
                left + cell_w / 2,
                top + cell_h + 3,
                scale=text_scale,
                ha="center",
                va="top",
            )
    return grid


# ---------------------------------------------------------------------------------------------
# Writing


def save_png(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write `image` as a PNG at `path` atomically; return the path.

    The image goes to a temporary file in the same folder, which then replaces `path` in one
    step, so a reader never sees a half-written figure. The folder is created if missing.

    Args:
        path: destination file, ending in ".png".
        image: (H, W) grey or (H, W, 3) BGR uint8 image.

    Raises:
        ValueError: the path does not end in .png, or the image is not uint8 (H, W[, 1|3]).
        ValueError: OpenCV could not encode the image.
        OSError: the file could not be written (a full disk names the file).
    """
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"{target}: expected a .png path")
    array = np.asarray(image)
    if (
        array.dtype != np.uint8
        or array.ndim not in (2, 3)
        or (array.ndim == 3 and array.shape[2] not in (1, 3))
        or array.size == 0
    ):
        raise ValueError(f"{target}: cannot save image of dtype {array.dtype}, shape {array.shape}")
    # encoded in memory, written by Python: a full disk is an OSError with its errno and the
    # file's name (cv2.imwrite only returns False)
    try:
        ok, encoded = cv2.imencode(".png", array)
    except cv2.error as exc:
        raise ValueError(f"{target}: OpenCV could not encode the PNG: {exc}") from exc
    if not ok:
        raise ValueError(f"{target}: OpenCV could not encode the PNG")
    atomic_write_bytes(target, encoded.tobytes())
    return target
