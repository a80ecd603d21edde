"""A what-if PNG: one sample's last-step raster before and after an edit, with a model's
prediction on each and the displacement between the two predictions.

Both panels are drawn in the sample frame (the target's frame at the last history step, which
is also the last raster's frame), target at the bottom-middle heading up, with a strip behind
it for the history. Background per pixel of the last step: LRA grey, traffic red, signal
channel (if any) as a coloured band (red/amber/green by state); in the edited panel LRA
pixels the edit removed are blue and pixels it added yellow. On top: history (orange dots),
true future (green), the prediction before (magenta) and, in the edited panel, after (cyan)
with a white line joining the two predictions at every future step.
"""

from __future__ import annotations

import cv2
import numpy as np

from sapi_sumo.scene.frames import to_canvas_px

_HEADER_PX = 82
_BEHIND_M = 22.0
BACKGROUND = (40, 40, 40)  # BGR
LRA = (150, 150, 150)
REMOVED = (255, 110, 40)
ADDED = (0, 230, 255)
HISTORY = (0, 160, 255)
FUTURE = (60, 180, 60)
BEFORE = (200, 0, 200)
AFTER = (255, 220, 0)
LINK = (255, 255, 255)
TEXT = (235, 235, 235)


def _signal_colour(value: int) -> tuple[int, int, int]:
    if value >= 192:
        return (40, 200, 40)  # G, g
    if value >= 128:
        return (0, 190, 255)  # s, y
    return (40, 40, 220)  # u, r


def _background(frame: np.ndarray, reference: np.ndarray | None, scale: int, pad: int):
    """BGR image of one raster step (C, H, W), `scale` times, `pad` rows added below."""
    _, h, w = frame.shape
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = BACKGROUND
    img[frame[0] > 0] = LRA
    if reference is not None:
        img[(reference[0] > 0) & (frame[0] == 0)] = REMOVED
        img[(reference[0] == 0) & (frame[0] > 0)] = ADDED
    if frame.shape[0] == 3:
        for value in np.unique(frame[2][frame[2] > 0]).tolist():
            img[frame[2] == value] = _signal_colour(int(value))
    cars = frame[1] > 0
    img[cars] = np.stack(
        [np.full(cars.sum(), 30), np.full(cars.sum(), 30), 80 + frame[1][cars] * 0.68], axis=1
    ).astype(np.uint8)
    big = cv2.resize(img, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    below = np.full((pad, w * scale, 3), BACKGROUND, np.uint8)
    return np.vstack([big, below])


def _line(image, points_px: np.ndarray, colour, thickness: int = 2, dots: bool = True) -> None:
    fixed = np.rint(points_px * 16).astype(np.int32)
    cv2.polylines(image, [fixed], False, colour, thickness, cv2.LINE_AA, 4)
    if dots:
        for point in fixed:
            cv2.circle(image, tuple(point), 3 * 16, colour, -1, cv2.LINE_AA, 4)


def _panel(
    frame: np.ndarray,
    reference: np.ndarray | None,
    metres_per_px: float,
    history: np.ndarray,
    future: np.ndarray,
    preds: list[tuple[np.ndarray, tuple[int, int, int]]],
    title: str,
    scale: int,
) -> np.ndarray:
    _, h, w = frame.shape
    pad = int(round(_BEHIND_M / metres_per_px * scale))
    image = _background(frame, reference, scale, pad)

    def px(xy: np.ndarray) -> np.ndarray:
        return to_canvas_px(
            np.asarray(xy, np.float64), metres_per_px / scale, (w * scale / 2, h * scale)
        )

    start = np.zeros((1, 2))
    for point in np.rint(px(history) * 16).astype(np.int32):
        cv2.circle(image, tuple(point), 3 * 16, HISTORY, -1, cv2.LINE_AA, 4)
    _line(image, px(np.vstack([start, future])), FUTURE)
    if len(preds) == 2:
        for a, b in zip(px(preds[0][0]), px(preds[1][0]), strict=True):
            _line(image, np.stack([a, b]), LINK, 1, dots=False)
    for pred, colour in preds:
        _line(image, px(np.vstack([start, pred])), colour)
    header = np.full((28, image.shape[1], 3), 25, np.uint8)
    cv2.putText(header, title, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT, 1, cv2.LINE_AA)
    body = np.vstack([header, image])
    body[:, -2:] = 90
    return body


def render_whatif(
    *,
    before: np.ndarray,
    after: np.ndarray,
    metres_per_px: float,
    history_xy_m: np.ndarray,
    future_xy_m: np.ndarray,
    pred_before_xy_m: np.ndarray,
    pred_after_xy_m: np.ndarray,
    title: str,
    subtitle: str,
    edit_label: str,
    scale: int = 5,
) -> np.ndarray:
    """BGR image of a what-if: before and after stacks (12, C, H, W) uint8 (their last step
    is drawn), trajectories (12, 2) / (15, 2) in the sample frame, metres; a title and up to
    two subtitle lines."""
    left = _panel(
        before[-1], None, metres_per_px, history_xy_m, future_xy_m,
        [(pred_before_xy_m, BEFORE)], "as recorded", scale,
    )  # fmt: skip
    right = _panel(
        after[-1], before[-1], metres_per_px, history_xy_m, future_xy_m,
        [(pred_before_xy_m, BEFORE), (pred_after_xy_m, AFTER)], f"edit: {edit_label}", scale,
    )  # fmt: skip
    body = np.hstack([left, right])
    header = np.full((_HEADER_PX, body.shape[1], 3), 25, np.uint8)
    cv2.putText(header, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT, 1, cv2.LINE_AA)
    for i, line in enumerate(subtitle.splitlines()[:2]):
        y = 38 + 17 * i
        cv2.putText(header, line, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, TEXT, 1, cv2.LINE_AA)
    legend = (
        ("history", HISTORY), ("true future", FUTURE), ("prediction", BEFORE),
        ("after edit", AFTER), ("LRA removed", REMOVED), ("LRA added", ADDED),
    )  # fmt: skip
    x = 8
    for name, colour in legend:
        cv2.rectangle(header, (x, 68), (x + 10, 76), colour, -1)
        cv2.putText(
            header, name, (x + 14, 76), cv2.FONT_HERSHEY_SIMPLEX, 0.36, TEXT, 1, cv2.LINE_AA
        )
        x += 20 + int(cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, 0.36, 1)[0][0])
    return np.vstack([header, body])


__all__ = ["render_whatif"]
