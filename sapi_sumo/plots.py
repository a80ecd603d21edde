"""Figures drawn with OpenCV: line charts, bar charts, image grids, and atomic PNG writing.

Every drawing function is pure: it returns a new BGR uint8 image of shape (height, width, 3)
on a white background and draws nothing on screen. `save_png` is the one function that
touches the disk. OpenCV's Hershey fonts are ASCII only; other characters come out as "?".
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

Color = tuple[int, int, int]

PALETTE_BGR: tuple[Color, ...] = (
    (178, 114, 0),  # blue
    (0, 94, 213),  # vermillion
    (115, 158, 0),  # bluish green
    (0, 159, 230),  # orange
    (167, 121, 204),  # reddish purple
    (233, 180, 86),  # sky blue
    (0, 0, 0),  # black
    (66, 228, 240),  # yellow (last: weak on white)
)
"""Okabe-Ito colour-blind-safe palette in OpenCV's BGR order, most legible on white first."""

FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE: Color = (255, 255, 255)
TEXT: Color = (40, 40, 40)
AXIS: Color = (90, 90, 90)
GRID: Color = (228, 228, 228)

MIN_SIZE_PX = (160, 120)
"""Smallest (width, height) a chart may be drawn at."""

MARKER_LIMIT = 40
"""Series with more points than this are drawn without markers (unless asked for)."""

_MARKERS = ("circle", "square", "triangle", "diamond")


# ---------------------------------------------------------------------------------------------
# Ticks and text


def _nice_number(value: float, round_up: bool) -> float:
    """1, 2, 5 or 10 times a power of ten, near `value` (rounded, or the next one up)."""
    exponent = math.floor(math.log10(value))
    fraction = value / 10**exponent
    if round_up:
        nice = 1.0 if fraction <= 1 else 2.0 if fraction <= 2 else 5.0 if fraction <= 5 else 10.0
    else:
        nice = 1.0 if fraction < 1.5 else 2.0 if fraction < 3 else 5.0 if fraction < 7 else 10.0
    return nice * 10**exponent


def nice_ticks(lo: float, hi: float, max_ticks: int = 6, integer: bool = False) -> np.ndarray:
    """Round tick values (steps of 1, 2 or 5 times a power of ten) lying within [lo, hi].

    Args:
        lo, hi: axis limits, lo < hi.
        max_ticks: rough upper bound on the number of ticks.
        integer: force a step of at least 1 (for epochs, step indices).

    Returns:
        (K,) increasing tick values, K >= 1 for any lo < hi.
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"need finite lo < hi, got {lo}, {hi}")
    step = _nice_number(_nice_number(hi - lo, round_up=False) / max(max_ticks - 1, 1), True)
    if integer:
        step = max(step, 1.0)
    first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
    ticks = np.arange(first, last + 1) * step
    return ticks if ticks.size else np.array([(lo + hi) / 2])


def _tick_label(value: float, step: float) -> str:
    """Format a tick with as many decimals as its step needs ("0.25", "10", never "-0")."""
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 2
    if abs(value) >= 1e6:
        return f"{value:.3g}"
    text = f"{value:.{decimals}f}"
    return "0" if float(text) == 0 else text


def _text_size(text: str, scale: float, thickness: int) -> tuple[int, int, int]:
    """(width, height above baseline, depth below baseline) of `text`, pixels."""
    (width, height), baseline = cv2.getTextSize(text, FONT, scale, thickness)
    return width, height, baseline


def _fit_text(text: str, max_width: int, scale: float, thickness: int) -> tuple[str, float]:
    """Shrink `scale` down to 80 % and then cut `text` short so it fits `max_width` pixels."""
    min_scale = 0.8 * scale
    while scale > min_scale and _text_size(text, scale, thickness)[0] > max_width:
        scale *= 0.92
    while len(text) > 1 and _text_size(text, scale, thickness)[0] > max_width:
        text = text[:-2] + "." if len(text) > 2 else text[:-1]
    return text, scale


def _put_text(
    image: np.ndarray,
    text: str,
    x: float,
    y: float,
    *,
    scale: float,
    color: Color = TEXT,
    thickness: int = 1,
    ha: str = "left",
    va: str = "baseline",
) -> None:
    """Draw `text` anchored at (x, y): ha in left|center|right, va in top|middle|baseline."""
    width, height, _ = _text_size(text, scale, thickness)
    dx = {"left": 0.0, "center": -width / 2, "right": -width}[ha]
    dy = {"top": height, "middle": height / 2, "baseline": 0.0}[va]
    org = (int(round(x + dx)), int(round(y + dy)))
    cv2.putText(image, text, org, FONT, scale, color, thickness, cv2.LINE_AA)


def _put_vertical_text(
    image: np.ndarray, text: str, x: int, y_center: int, *, scale: float, thickness: int = 1
) -> None:
    """Draw `text` rotated 90 degrees counter-clockwise, its left edge at x, centred on y."""
    width, height, depth = _text_size(text, scale, thickness)
    strip = np.full((height + depth + 4, width + 4, 3), 255, np.uint8)
    _put_text(strip, text, 2, 2, scale=scale, thickness=thickness, va="top")
    strip = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    top = max(0, min(image.shape[0] - strip.shape[0], y_center - strip.shape[0] // 2))
    strip = strip[: image.shape[0] - top, : image.shape[1] - x]
    region = image[top : top + strip.shape[0], x : x + strip.shape[1]]
    np.minimum(region, strip, out=region)  # dark text over whatever is there


# ---------------------------------------------------------------------------------------------
# Shared chart frame


def _check_size(width: int, height: int) -> float:
    """Validate a chart size; return the font/line scale factor relative to 800 x 500."""
    if width < MIN_SIZE_PX[0] or height < MIN_SIZE_PX[1]:
        raise ValueError(f"chart size {width}x{height} below minimum {MIN_SIZE_PX}")
    return float(np.clip(min(width / 800, height / 500), 0.8, 2.0))


def _padded_limits(lo: float, hi: float, fraction: float = 0.05) -> tuple[float, float]:
    """Axis limits around data in [lo, hi], with `fraction` margin; a flat range is widened."""
    if hi - lo < 1e-12 * max(1.0, abs(lo), abs(hi)):
        half = 0.5 * abs(lo) if lo != 0 else 0.5
        return lo - half, hi + half
    margin = fraction * (hi - lo)
    return lo - margin, hi + margin


class _Frame:
    """Plot area in pixels and the data -> pixel mapping of one chart."""

    def __init__(
        self, box: tuple[int, int, int, int], x_lim: tuple[float, float], y_lim: tuple[float, float]
    ) -> None:
        self.left, self.top, self.right, self.bottom = box
        self.x_lim, self.y_lim = x_lim, y_lim

    def to_px(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """(K,) data x and y -> (K, 2) int32 pixel coordinates (y grows downwards)."""
        (x0, x1), (y0, y1) = self.x_lim, self.y_lim
        px = self.left + (xs - x0) / (x1 - x0) * (self.right - self.left)
        py = self.bottom - (ys - y0) / (y1 - y0) * (self.bottom - self.top)
        return np.stack([px, py], axis=-1).round().astype(np.int32)


def _draw_frame(
    image: np.ndarray,
    *,
    title: str,
    x_label: str,
    y_label: str,
    y_lim: tuple[float, float],
    x_lim: tuple[float, float] | None,
    x_integer: bool,
    scale: float,
) -> _Frame:
    """Draw title, axis labels, y ticks (and x ticks when `x_lim` is given) and grid."""
    height, width = image.shape[:2]
    tick_scale, label_scale = 0.45 * scale, 0.55 * scale
    y_ticks = nice_ticks(*y_lim, max_ticks=max(3, int(height / (60 * scale))))
    y_step = float(np.diff(y_ticks)[0]) if y_ticks.size > 1 else abs(y_ticks[0]) or 1.0
    y_texts = [_tick_label(v, y_step) for v in y_ticks]

    _, label_h, label_d = _text_size("Ag", label_scale, 1)
    tick_w = max(_text_size(t, tick_scale, 1)[0] for t in y_texts)
    _, tick_h, tick_d = _text_size("0", tick_scale, 1)
    left = int(8 * scale) + (label_h + label_d + int(10 * scale) if y_label else 0)
    left += tick_w + int(10 * scale)
    top = int(44 * scale) if title else int(16 * scale)
    bottom = height - int(12 * scale) - (tick_h + tick_d + int(8 * scale))
    bottom -= label_h + label_d + int(8 * scale) if x_label else 0
    right = width - int(20 * scale)
    frame = _Frame((left, top, right, bottom), x_lim or (0.0, 1.0), y_lim)

    if title:
        text, title_scale = _fit_text(title, width - int(20 * scale), 0.7 * scale, 2)
        _put_text(
            image,
            text,
            width / 2,
            int(14 * scale),
            scale=title_scale,
            thickness=2,
            ha="center",
            va="top",
        )
    tick_len = int(5 * scale)
    for value, text in zip(y_ticks, y_texts, strict=True):
        py = int(frame.to_px(np.array([0.0]), np.array([value]))[0, 1])
        cv2.line(image, (left, py), (right, py), GRID, 1)
        cv2.line(image, (left - tick_len, py), (left, py), AXIS, 1)
        _put_text(image, text, left - tick_len - 3, py, scale=tick_scale, ha="right", va="middle")
    if x_lim is not None:
        x_ticks = nice_ticks(*x_lim, max_ticks=max(3, int(width / (90 * scale))), integer=x_integer)
        x_step = float(np.diff(x_ticks)[0]) if x_ticks.size > 1 else 1.0
        for value in x_ticks:
            px = int(frame.to_px(np.array([value]), np.array([0.0]))[0, 0])
            cv2.line(image, (px, top), (px, bottom), GRID, 1)
            cv2.line(image, (px, bottom), (px, bottom + tick_len), AXIS, 1)
            _put_text(
                image,
                _tick_label(value, x_step),
                px,
                bottom + tick_len + 3,
                scale=tick_scale,
                ha="center",
                va="top",
            )
    cv2.rectangle(image, (left, top), (right, bottom), AXIS, 1)
    if x_label:
        _put_text(
            image,
            x_label,
            (left + right) / 2,
            height - int(10 * scale) - label_d,
            scale=label_scale,
            ha="center",
        )
    if y_label:
        _put_vertical_text(image, y_label, int(8 * scale), (top + bottom) // 2, scale=label_scale)
    return frame


# ---------------------------------------------------------------------------------------------
# Line chart


def _finite_runs(mask: np.ndarray) -> list[slice]:
    """Maximal runs of True in a (K,) bool mask, as slices."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [slice(start, stop) for start, stop in zip(edges[::2], edges[1::2], strict=True)]


def _draw_polyline(
    image: np.ndarray, points: np.ndarray, color: Color | int, thickness: int, dash_px: int
) -> None:
    """Draw a (K, 2) pixel polyline, solid when dash_px == 0, else dashed with that period."""
    if dash_px <= 0:
        cv2.polylines(image, [points], False, color, thickness, cv2.LINE_AA)
        return
    pts = points.astype(np.float64)
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    start_at = np.concatenate([[0.0], np.cumsum(seg_len)])  # arc length at each vertex
    on = dash_px * 0.6
    for dash_start in np.arange(0.0, start_at[-1], dash_px):
        # points of the polyline between arc lengths dash_start and dash_start + on
        s = np.concatenate(
            [
                [dash_start],
                start_at[(start_at > dash_start) & (start_at < dash_start + on)],
                [min(dash_start + on, start_at[-1])],
            ]
        )
        xs = np.interp(s, start_at, pts[:, 0])
        ys = np.interp(s, start_at, pts[:, 1])
        dash = np.stack([xs, ys], axis=-1).round().astype(np.int32)
        cv2.polylines(image, [dash], False, color, thickness, cv2.LINE_AA)


def _draw_marker(
    image: np.ndarray, center: np.ndarray, shape: str, size: int, color: Color
) -> None:
    """Draw one filled marker of half-size `size` pixels at pixel `center`."""
    cx, cy = int(center[0]), int(center[1])
    if shape == "circle":
        cv2.circle(image, (cx, cy), size, color, -1, cv2.LINE_AA)
        return
    if shape == "square":
        offsets = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
        size = max(1, int(round(size * 0.85)))
    elif shape == "triangle":
        offsets = [(0, -1.15), (1.1, 0.8), (-1.1, 0.8)]
    else:  # diamond
        offsets = [(0, -1.25), (1.1, 0), (0, 1.25), (-1.1, 0)]
    polygon = np.array([[cx + dx * size, cy + dy * size] for dx, dy in offsets], np.int32)
    cv2.fillPoly(image, [polygon], color, cv2.LINE_AA)


def _legend_size(names: Sequence[str], scale: float) -> tuple[int, int, int]:
    """(box width, box height, row height) of a legend for `names`, pixels."""
    text_scale = 0.5 * scale
    row_h = int(22 * scale)
    text_w = max(_text_size(name, text_scale, 1)[0] for name in names)
    return int(46 * scale) + text_w + int(10 * scale), row_h * len(names) + int(8 * scale), row_h


def _pick_legend_corner(
    ink: np.ndarray, frame: _Frame, box_w: int, box_h: int, inset: int
) -> tuple[int, int]:
    """Top-left pixel of the plot corner whose legend box would cover the fewest data pixels."""
    corners = [
        (frame.right - inset - box_w, frame.top + inset),  # top right first on ties
        (frame.left + inset, frame.top + inset),
        (frame.right - inset - box_w, frame.bottom - inset - box_h),
        (frame.left + inset, frame.bottom - inset - box_h),
    ]
    covered = [int(ink[max(y, 0) : y + box_h, max(x, 0) : x + box_w].sum()) for x, y in corners]
    return corners[int(np.argmin(covered))]


def line_chart(
    series: Mapping[str, tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]],
    *,
    title: str,
    x_label: str,
    y_label: str,
    width: int = 800,
    height: int = 500,
    dashed: set[str] | None = None,
    markers: bool | None = None,
) -> np.ndarray:
    """Line chart with one coloured line per series, ticks, grid, legend and title.

    Used for training curves (loss or ADE per epoch; a dashed line for validation) and for
    displacement error against prediction step, one line per model.

    Non-finite points (NaN, inf) break a line into pieces; a point with no finite neighbour
    still shows as a marker. A chart with no finite point at all shows "no data". When every
    x value is a whole number, x ticks are too.

    Args:
        series: name -> (xs, ys), two (K,) sequences of equal length; drawn in order, with
            colours from PALETTE_BGR and marker shapes cycling.
        title, x_label, y_label: texts; an empty string leaves the text out.
        width, height: image size, pixels.
        dashed: names of series drawn dashed.
        markers: draw a marker at every point; None = only for series of at most
            MARKER_LIMIT points.

    Returns:
        (height, width, 3) BGR uint8 image.
    """
    scale = _check_size(width, height)
    dashed = dashed or set()
    data: list[tuple[str, np.ndarray, np.ndarray]] = []
    for name, (xs, ys) in series.items():
        x_arr = np.asarray(xs, dtype=np.float64).reshape(-1)
        y_arr = np.asarray(ys, dtype=np.float64).reshape(-1)
        if x_arr.shape != y_arr.shape:
            raise ValueError(f"series {name!r}: {x_arr.size} x values but {y_arr.size} y values")
        data.append((name, x_arr, y_arr))

    finite_x = np.concatenate([x[np.isfinite(x) & np.isfinite(y)] for _, x, y in data] + [[]])
    finite_y = np.concatenate([y[np.isfinite(x) & np.isfinite(y)] for _, x, y in data] + [[]])
    has_data = finite_x.size > 0
    if has_data:
        x_lim = _padded_limits(float(finite_x.min()), float(finite_x.max()), 0.03)
        y_lim = _padded_limits(float(finite_y.min()), float(finite_y.max()))
        x_integer = bool(np.all(finite_x == np.round(finite_x)))
    else:
        x_lim, y_lim, x_integer = (0.0, 1.0), (0.0, 1.0), False

    image = np.full((height, width, 3), 255, np.uint8)
    frame = _draw_frame(
        image,
        title=title,
        x_label=x_label,
        y_label=y_label,
        y_lim=y_lim,
        x_lim=x_lim,
        x_integer=x_integer,
        scale=scale,
    )
    if not has_data:
        _put_text(
            image,
            "no data",
            (frame.left + frame.right) / 2,
            (frame.top + frame.bottom) / 2,
            scale=0.7 * scale,
            color=AXIS,
            ha="center",
            va="middle",
        )

    thickness = max(1, int(round(2 * scale)))
    marker_px = max(2, int(round(4 * scale)))
    dash_px = int(14 * scale)
    ink = np.zeros((height, width), np.uint8)  # where data is drawn, to place the legend
    for index, (name, xs, ys) in enumerate(data):
        color = PALETTE_BGR[index % len(PALETTE_BGR)]
        shape = _MARKERS[index % len(_MARKERS)]
        finite = np.isfinite(xs) & np.isfinite(ys)
        points = frame.to_px(np.where(finite, xs, 0.0), np.where(finite, ys, 0.0))
        show_all = markers if markers is not None else xs.size <= MARKER_LIMIT
        for run in _finite_runs(finite):
            run_points = points[run]
            if len(run_points) > 1:
                _draw_polyline(
                    image, run_points, color, thickness, dash_px if name in dashed else 0
                )
                cv2.polylines(ink, [run_points], False, 1, thickness + 2 * marker_px)
            if show_all or len(run_points) == 1:
                for point in run_points:
                    _draw_marker(image, point, shape, marker_px, color)
                    cv2.circle(ink, (int(point[0]), int(point[1])), marker_px + 1, 1, -1)

    if data:
        names = [name for name, _, _ in data]
        box_w, box_h, row_h = _legend_size(names, scale)
        x0, y0 = _pick_legend_corner(ink, frame, box_w, box_h, int(8 * scale))
        cv2.rectangle(image, (x0, y0), (x0 + box_w, y0 + box_h), WHITE, -1)
        cv2.rectangle(image, (x0, y0), (x0 + box_w, y0 + box_h), AXIS, 1)
        for index, name in enumerate(names):
            color = PALETTE_BGR[index % len(PALETTE_BGR)]
            cy = y0 + int(4 * scale) + row_h * index + row_h // 2
            sample = np.array([[x0 + int(8 * scale), cy], [x0 + int(36 * scale), cy]], np.int32)
            _draw_polyline(
                image, sample, color, thickness, int(10 * scale) if name in dashed else 0
            )
            _draw_marker(
                image, sample.mean(axis=0), _MARKERS[index % len(_MARKERS)], marker_px, color
            )
            _put_text(image, name, x0 + int(46 * scale), cy, scale=0.5 * scale, va="middle")
    return image


# ---------------------------------------------------------------------------------------------
# Bar chart


def bar_chart(
    values: Mapping[str, float],
    *,
    title: str,
    y_label: str,
    width: int = 800,
    height: int = 500,
    value_format: str = "{:.2f}",
    colors: Sequence[Color] | None = None,
) -> np.ndarray:
    """Vertical bar chart, one bar per entry, its value written on top and its name below.

    The y axis always includes 0; negative values hang below it. A NaN value gets no bar and
    the text "n/a".

    Args:
        values: bar name -> value, drawn left to right in order.
        title, y_label: texts; an empty string leaves the text out.
        width, height: image size, pixels.
        value_format: format of the number written on each bar.
        colors: BGR colour per bar, cycling; default PALETTE_BGR.

    Returns:
        (height, width, 3) BGR uint8 image.
    """
    scale = _check_size(width, height)
    colors = list(colors) if colors else list(PALETTE_BGR)
    names = list(values)
    numbers = np.array([float(values[name]) for name in names], dtype=np.float64)
    finite = numbers[np.isfinite(numbers)]
    lo = min(0.0, float(finite.min())) if finite.size else 0.0
    hi = max(0.0, float(finite.max())) if finite.size else 1.0
    if hi == lo:
        hi = lo + 1.0
    span = hi - lo
    y_lim = (lo - (0.12 * span if lo < 0 else 0.0), hi + (0.12 * span if hi > 0 else 0.0))

    image = np.full((height, width, 3), 255, np.uint8)
    frame = _draw_frame(
        image,
        title=title,
        x_label="",
        y_label=y_label,
        y_lim=y_lim,
        x_lim=None,
        x_integer=False,
        scale=scale,
    )
    if not names:
        _put_text(
            image,
            "no data",
            (frame.left + frame.right) / 2,
            (frame.top + frame.bottom) / 2,
            scale=0.7 * scale,
            color=AXIS,
            ha="center",
            va="middle",
        )
        return image

    slot = (frame.right - frame.left) / len(names)
    bar_w = max(1.0, min(0.7 * slot, 120 * scale))
    zero_y = int(frame.to_px(np.array([0.0]), np.array([0.0]))[0, 1])
    text_scale = 0.5 * scale
    for index, (name, value) in enumerate(zip(names, numbers, strict=True)):
        cx = frame.left + slot * (index + 0.5)
        label, label_scale = _fit_text(name, int(slot) - 4, text_scale, 1)
        _put_text(
            image,
            label,
            cx,
            frame.bottom + int(8 * scale),
            scale=label_scale,
            ha="center",
            va="top",
        )
        if not math.isfinite(value):
            _put_text(
                image, "n/a", cx, zero_y - int(6 * scale), scale=text_scale, color=AXIS, ha="center"
            )
            continue
        top_y = int(frame.to_px(np.array([0.0]), np.array([value]))[0, 1])
        x0, x1 = int(round(cx - bar_w / 2)), int(round(cx + bar_w / 2))
        cv2.rectangle(
            image,
            (x0, min(top_y, zero_y)),
            (x1, max(top_y, zero_y)),
            colors[index % len(colors)],
            -1,
        )
        number, number_scale = _fit_text(value_format.format(value), int(slot) - 2, text_scale, 1)
        if value >= 0:
            _put_text(image, number, cx, top_y - int(5 * scale), scale=number_scale, ha="center")
        else:
            _put_text(
                image, number, cx, top_y + int(5 * scale), scale=number_scale, ha="center", va="top"
            )
    cv2.line(image, (frame.left, zero_y), (frame.right, zero_y), AXIS, 1)
    return image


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
    _, text_h, text_d = _text_size("Ag", label_scale, 1)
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
            text, text_scale = _fit_text(str(labels[index]), cell_w, label_scale, 1)
            _put_text(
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
        OSError: OpenCV could not encode or write the file.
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
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".png", dir=target.parent)
    os.close(fd)
    try:
        try:
            written = cv2.imwrite(tmp_name, array)
        except cv2.error as exc:
            raise OSError(f"{target}: OpenCV could not write the PNG: {exc}") from exc
        if not written:
            raise OSError(f"{target}: OpenCV could not write the PNG (cv2.imwrite returned False)")
        os.chmod(tmp_name, 0o644)  # mkstemp creates 0600; figures are meant to be shared
        os.replace(tmp_name, target)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return target
