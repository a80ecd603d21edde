"""Chart furniture drawn with OpenCV: palette, ticks, text, the axes frame, lines, markers,
legends. Shared by `viz.charts` and `viz.grid`.

Every drawing function is pure (it returns or fills a BGR uint8 image) and draws nothing on
screen. OpenCV's Hershey fonts are ASCII only; other characters come out as "?".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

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

MARKERS = ("circle", "square", "triangle", "diamond")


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


def text_size(text: str, scale: float, thickness: int) -> tuple[int, int, int]:
    """(width, height above baseline, depth below baseline) of `text`, pixels."""
    (width, height), baseline = cv2.getTextSize(text, FONT, scale, thickness)
    return width, height, baseline


def fit_text(text: str, max_width: int, scale: float, thickness: int) -> tuple[str, float]:
    """Shrink `scale` down to 80 % and then cut `text` short so it fits `max_width` pixels."""
    min_scale = 0.8 * scale
    while scale > min_scale and text_size(text, scale, thickness)[0] > max_width:
        scale *= 0.92
    while len(text) > 1 and text_size(text, scale, thickness)[0] > max_width:
        text = text[:-2] + "." if len(text) > 2 else text[:-1]
    return text, scale


def put_text(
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
    width, height, _ = text_size(text, scale, thickness)
    dx = {"left": 0.0, "center": -width / 2, "right": -width}[ha]
    dy = {"top": height, "middle": height / 2, "baseline": 0.0}[va]
    org = (int(round(x + dx)), int(round(y + dy)))
    cv2.putText(image, text, org, FONT, scale, color, thickness, cv2.LINE_AA)


def _put_vertical_text(
    image: np.ndarray, text: str, x: int, y_center: int, *, scale: float, thickness: int = 1
) -> None:
    """Draw `text` rotated 90 degrees counter-clockwise, its left edge at x, centred on y."""
    width, height, depth = text_size(text, scale, thickness)
    strip = np.full((height + depth + 4, width + 4, 3), 255, np.uint8)
    put_text(strip, text, 2, 2, scale=scale, thickness=thickness, va="top")
    strip = np.asarray(cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE), np.uint8)
    top = max(0, min(image.shape[0] - strip.shape[0], y_center - strip.shape[0] // 2))
    strip = strip[: image.shape[0] - top, : image.shape[1] - x]
    region = image[top : top + strip.shape[0], x : x + strip.shape[1]]
    np.minimum(region, strip, out=region)  # dark text over whatever is there


# ---------------------------------------------------------------------------------------------
# Shared chart frame


def check_size(width: int, height: int) -> float:
    """Validate a chart size; return the font/line scale factor relative to 800 x 500."""
    if width < MIN_SIZE_PX[0] or height < MIN_SIZE_PX[1]:
        raise ValueError(f"chart size {width}x{height} below minimum {MIN_SIZE_PX}")
    return float(np.clip(min(width / 800, height / 500), 0.8, 2.0))


def padded_limits(lo: float, hi: float, fraction: float = 0.05) -> tuple[float, float]:
    """Axis limits around data in [lo, hi], with `fraction` margin; a flat range is widened."""
    if hi - lo < 1e-12 * max(1.0, abs(lo), abs(hi)):
        half = 0.5 * abs(lo) if lo != 0 else 0.5
        return lo - half, hi + half
    margin = fraction * (hi - lo)
    return lo - margin, hi + margin


class ChartFrame:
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


def draw_frame(
    image: np.ndarray,
    *,
    title: str,
    x_label: str,
    y_label: str,
    y_lim: tuple[float, float],
    x_lim: tuple[float, float] | None,
    x_integer: bool,
    scale: float,
) -> ChartFrame:
    """Draw title, axis labels, y ticks (and x ticks when `x_lim` is given) and grid."""
    height, width = image.shape[:2]
    tick_scale, label_scale = 0.45 * scale, 0.55 * scale
    y_ticks = nice_ticks(*y_lim, max_ticks=max(3, int(height / (60 * scale))))
    y_step = float(np.diff(y_ticks)[0]) if y_ticks.size > 1 else abs(y_ticks[0]) or 1.0
    y_texts = [_tick_label(v, y_step) for v in y_ticks]

    _, label_h, label_d = text_size("Ag", label_scale, 1)
    tick_w = max(text_size(t, tick_scale, 1)[0] for t in y_texts)
    _, tick_h, tick_d = text_size("0", tick_scale, 1)
    left = int(8 * scale) + (label_h + label_d + int(10 * scale) if y_label else 0)
    left += tick_w + int(10 * scale)
    top = int(44 * scale) if title else int(16 * scale)
    bottom = height - int(12 * scale) - (tick_h + tick_d + int(8 * scale))
    bottom -= label_h + label_d + int(8 * scale) if x_label else 0
    right = width - int(20 * scale)
    frame = ChartFrame((left, top, right, bottom), x_lim or (0.0, 1.0), y_lim)

    if title:
        text, title_scale = fit_text(title, width - int(20 * scale), 0.7 * scale, 2)
        put_text(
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
        put_text(image, text, left - tick_len - 3, py, scale=tick_scale, ha="right", va="middle")
    if x_lim is not None:
        x_ticks = nice_ticks(*x_lim, max_ticks=max(3, int(width / (90 * scale))), integer=x_integer)
        x_step = float(np.diff(x_ticks)[0]) if x_ticks.size > 1 else 1.0
        for value in x_ticks:
            px = int(frame.to_px(np.array([value]), np.array([0.0]))[0, 0])
            cv2.line(image, (px, top), (px, bottom), GRID, 1)
            cv2.line(image, (px, bottom), (px, bottom + tick_len), AXIS, 1)
            put_text(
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
        put_text(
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


def finite_runs(mask: np.ndarray) -> list[slice]:
    """Maximal runs of True in a (K,) bool mask, as slices."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [slice(start, stop) for start, stop in zip(edges[::2], edges[1::2], strict=True)]


def draw_polyline(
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


def draw_marker(image: np.ndarray, center: np.ndarray, shape: str, size: int, color: Color) -> None:
    """Draw one filled marker of half-size `size` pixels at pixel `center`."""
    cx, cy = int(center[0]), int(center[1])
    if shape == "circle":
        cv2.circle(image, (cx, cy), size, color, -1, cv2.LINE_AA)
        return
    if shape == "square":
        offsets: list[tuple[float, float]] = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
        size = max(1, int(round(size * 0.85)))
    elif shape == "triangle":
        offsets = [(0, -1.15), (1.1, 0.8), (-1.1, 0.8)]
    else:  # diamond
        offsets = [(0, -1.25), (1.1, 0), (0, 1.25), (-1.1, 0)]
    polygon = np.array([[cx + dx * size, cy + dy * size] for dx, dy in offsets], np.int32)
    cv2.fillPoly(image, [polygon], color, cv2.LINE_AA)


def legend_size(names: Sequence[str], scale: float) -> tuple[int, int, int]:
    """(box width, box height, row height) of a legend for `names`, pixels."""
    text_scale = 0.5 * scale
    row_h = int(22 * scale)
    text_w = max(text_size(name, text_scale, 1)[0] for name in names)
    return int(46 * scale) + text_w + int(10 * scale), row_h * len(names) + int(8 * scale), row_h


def pick_legend_corner(
    ink: np.ndarray, frame: ChartFrame, box_w: int, box_h: int, inset: int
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
