"""Tests for sapi_sumo.viz: image sizes, NaN handling, grid arithmetic, PNG writing."""

from __future__ import annotations

import errno
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sapi_sumo.viz import axes, charts
from sapi_sumo.viz import grid as vgrid

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
STEPS = np.arange(1, 16)


def assert_chart(image: np.ndarray, width: int, height: int) -> None:
    """A chart is (height, width, 3) uint8 on white, with something drawn on it."""
    assert image.shape == (height, width, 3)
    assert image.dtype == np.uint8
    assert image[0, 0].tolist() == [255, 255, 255]
    assert (image < 200).any()


@pytest.mark.parametrize(
    ("width", "height"),
    [
        pytest.param(800, 500, id="default"),
        pytest.param(320, 240, id="small"),
        pytest.param(1600, 900, id="large"),
    ],
)
def test_line_chart_size(width: int, height: int) -> None:
    series = {"sapi": (STEPS, 0.1 * STEPS**1.5), "lstm": (STEPS, 0.2 * STEPS**1.5)}
    image = charts.line_chart(
        series, title="t", x_label="x", y_label="y", width=width, height=height, dashed={"lstm"}
    )
    assert_chart(image, width, height)


def test_line_chart_uses_palette_colours() -> None:
    series = {"a": (STEPS, STEPS), "b": (STEPS, 2.0 * STEPS)}
    image = charts.line_chart(series, title="", x_label="", y_label="")
    for color in axes.PALETTE_BGR[:2]:
        assert np.all(image == np.array(color, np.uint8), axis=-1).any(), color


@pytest.mark.parametrize(
    "series",
    [
        pytest.param({"a": (STEPS, np.where(STEPS % 4 == 0, np.nan, STEPS))}, id="nan_gaps"),
        pytest.param({"a": ([1.0, 2.0], [math.nan, math.nan])}, id="all_nan"),
        pytest.param({"a": ([1.0, 2.0, 3.0], [1.0, math.inf, 2.0])}, id="inf"),
        pytest.param({"a": ([], [])}, id="empty_series"),
        pytest.param({}, id="no_series"),
        pytest.param({"a": ([3.0], [7.0])}, id="single_point"),
        pytest.param({"a": (STEPS, np.full(15, 2.5))}, id="flat"),
        pytest.param({"a": (np.arange(200), np.sin(np.arange(200) / 10))}, id="many_points"),
    ],
)
def test_line_chart_degenerate_data(series: dict) -> None:
    image = charts.line_chart(series, title="edge", x_label="x", y_label="y", width=400, height=300)
    assert image.shape == (300, 400, 3)


def test_line_chart_rejects_mismatched_series() -> None:
    with pytest.raises(ValueError, match="'bad'"):
        charts.line_chart({"bad": ([1, 2, 3], [1, 2])}, title="", x_label="", y_label="")


def test_chart_rejects_tiny_size() -> None:
    with pytest.raises(ValueError, match="minimum"):
        charts.bar_chart({"a": 1.0}, title="", y_label="", width=50, height=50)


@pytest.mark.parametrize(
    "values",
    [
        pytest.param({"resnet": 4.68, "lstm": 2.9, "sapi": 1.84}, id="positive"),
        pytest.param({"a": -1.0, "b": 2.0}, id="negative"),
        pytest.param({"a": math.nan, "b": 1.0}, id="nan"),
        pytest.param({"a": 0.0}, id="zero"),
        pytest.param({}, id="empty"),
        pytest.param({f"model number {i}": float(i) for i in range(12)}, id="many_long_names"),
    ],
)
def test_bar_chart_size(values: dict[str, float]) -> None:
    image = charts.bar_chart(values, title="ADE", y_label="m", width=640, height=360)
    assert_chart(image, 640, 360)


@pytest.mark.parametrize(
    ("lo", "hi", "integer", "expected"),
    [
        pytest.param(0.0, 1.0, False, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0], id="unit"),
        pytest.param(0.3, 6.2, False, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], id="seconds"),
        pytest.param(-0.1, 2.1, True, [0.0, 1.0, 2.0], id="integer_step"),
        pytest.param(12.0, 13.0, False, [12.0, 12.2, 12.4, 12.6, 12.8, 13.0], id="offset"),
    ],
)
def test_nice_ticks(lo: float, hi: float, integer: bool, expected: list[float]) -> None:
    np.testing.assert_allclose(axes.nice_ticks(lo, hi, integer=integer), expected)


@pytest.mark.parametrize(
    ("sizes", "cols", "labels", "cell", "expected_shape"),
    [
        # 5 images, 3 columns -> 2 rows of 32 x 32 cells, pad 4: (2*32+3*4, 3*32+4*4)
        pytest.param([(32, 32)] * 5, 3, False, None, (76, 112, 3), id="two_rows"),
        pytest.param([(32, 32)] * 2, 8, False, None, (40, 76, 3), id="cols_capped_by_count"),
        pytest.param([(16, 16), (8, 24)], 2, False, None, (24, 60, 3), id="cell_is_largest"),
        pytest.param([(16, 16)] * 4, 2, False, (64, 48), (140, 108, 3), id="upscaled_cells"),
    ],
)
def test_image_grid_shape(
    sizes: list[tuple[int, int]],
    cols: int,
    labels: bool,
    cell: tuple[int, int] | None,
    expected_shape: tuple[int, int, int],
) -> None:
    images = [np.zeros(size, np.uint8) for size in sizes]
    grid = vgrid.image_grid(images, cols, pad=4, cell_size=cell)
    assert grid.shape == expected_shape
    assert grid.dtype == np.uint8


def test_image_grid_labels_add_a_strip_per_row() -> None:
    images = [np.zeros((32, 32), np.uint8)] * 4
    plain = vgrid.image_grid(images, 2)
    labelled = vgrid.image_grid(images, 2, labels=["a", "b", "c", "d"])
    strip = (labelled.shape[0] - plain.shape[0]) / 2
    assert strip > 0 and strip.is_integer()
    assert labelled.shape[1] == plain.shape[1]


def test_image_grid_upscales_with_nearest_neighbour() -> None:
    checker = np.array([[0, 255], [255, 0]], np.uint8)
    grid = vgrid.image_grid([checker], 1, pad=0, cell_size=(8, 8))
    expected = np.kron(checker, np.ones((4, 4), np.uint8))
    np.testing.assert_array_equal(grid[:, :, 0], expected)
    np.testing.assert_array_equal(grid[:, :, 2], expected)


def test_image_grid_mixes_grey_bool_and_bgr() -> None:
    images = [
        np.zeros((10, 10), np.uint8),
        np.ones((10, 10), bool),
        np.full((10, 10, 3), (255, 0, 0), np.uint8),
        np.zeros((10, 10, 1), np.uint8),
    ]
    grid = vgrid.image_grid(images, 4, pad=0)
    assert grid.shape == (10, 40, 3)
    assert grid[5, 15].tolist() == [255, 255, 255]
    assert grid[5, 25].tolist() == [255, 0, 0]


@pytest.mark.parametrize(
    ("images", "cols", "labels"),
    [
        pytest.param([], 2, None, id="no_images"),
        pytest.param([np.zeros((4, 4), np.uint8)], 0, None, id="zero_cols"),
        pytest.param([np.zeros((4, 4), np.uint8)], 1, ["a", "b"], id="label_count"),
        pytest.param([np.zeros((4, 4), np.float32)], 1, None, id="float_image"),
        pytest.param([np.zeros((4, 4, 2), np.uint8)], 1, None, id="two_channels"),
    ],
)
def test_image_grid_rejects_bad_input(images: list, cols: int, labels: list | None) -> None:
    with pytest.raises(ValueError):
        vgrid.image_grid(images, cols, labels)


@pytest.mark.parametrize(
    "image",
    [
        pytest.param(np.full((30, 40, 3), (10, 20, 30), np.uint8), id="bgr"),
        pytest.param(np.arange(1200, dtype=np.uint8).reshape(30, 40), id="grey"),
    ],
)
def test_save_png_round_trip(tmp_path: Path, image: np.ndarray) -> None:
    path = tmp_path / "figures" / "chart.png"
    assert vgrid.save_png(path, image) == path
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(back, image)
    assert [p.name for p in path.parent.iterdir()] == ["chart.png"]  # no temp file left


def test_save_png_replaces_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "chart.png"
    path.write_bytes(b"old")
    chart = charts.bar_chart({"a": 1.0}, title="", y_label="")
    vgrid.save_png(path, chart)
    assert cv2.imread(str(path)).shape == chart.shape


@pytest.mark.parametrize(
    ("name", "image"),
    [
        pytest.param("chart.jpg", np.zeros((4, 4, 3), np.uint8), id="not_png"),
        pytest.param("chart.png", np.zeros((4, 4, 3), np.float64), id="float"),
        pytest.param("chart.png", np.zeros((0, 4, 3), np.uint8), id="empty"),
    ],
)
def test_save_png_rejects_bad_input(tmp_path: Path, name: str, image: np.ndarray) -> None:
    with pytest.raises(ValueError, match=name):
        vgrid.save_png(tmp_path / name, image)
    assert list(tmp_path.iterdir()) == []


def test_save_png_failure_is_clear_and_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(vgrid.cv2, "imencode", lambda *_: (False, None))
    with pytest.raises(ValueError, match="chart.png"):
        vgrid.save_png(tmp_path / "chart.png", np.zeros((4, 4, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()

    def full(self, data):  # a full disk: write(2) fails with ENOSPC, no file name
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(OSError, match="chart.png") as caught:
        vgrid.save_png(tmp_path / "chart.png", np.zeros((4, 4, 3), np.uint8))
    assert caught.value.errno == errno.ENOSPC and caught.value.filename.endswith("chart.png")
    assert list(tmp_path.iterdir()) == []
