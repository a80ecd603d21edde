"""Evaluation and report: table vs saved predictions, figures, errors, example picking."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from sapi_sumo.commands.evaluate import expand_runs
from sapi_sumo.config import ConfigError
from sapi_sumo.data.manifest import open_dataset
from sapi_sumo.data.shards import read_split_table
from sapi_sumo.learn.checkpoint import save_checkpoint
from sapi_sumo.learn.metrics import (
    METRIC_KEYS,
    MULTIMODAL_KEYS,
    multimodal_metrics,
    paper_metrics,
    per_step_errors,
)
from sapi_sumo.learn.predict import constant_velocity_xy, predict_split
from sapi_sumo.models.registry import create_model
from sapi_sumo.report.build import write_report
from sapi_sumo.report.examples import EXAMPLE_KINDS, MOVING_MPS, pick_examples
from sapi_sumo.scene.render_sample import ViewConfig, render_scenario


def test_table_equals_recomputation_from_saved_predictions(report):
    out, _ = report
    results = json.loads((out / "results.json").read_text())
    # paper order, the multi-modal SAPI after SAPI
    assert [m["model"] for m in results["models"]] == ["constant_velocity", "sapi", "sapi_k6"]
    markdown = (out / "results.md").read_text()
    for entry in results["models"]:
        saved = np.load(out / entry["predictions_file"])
        assert saved["pred"].shape == saved["gt"].shape == (entry["metrics"]["count"], 15, 2)
        assert len(saved["sample_id"]) == entry["metrics"]["count"]
        again = paper_metrics(saved["pred"], saved["gt"])
        for key in METRIC_KEYS:
            assert entry["metrics"][key] == pytest.approx(again[key], rel=1e-9, abs=1e-12)
        k = 6 if entry["model"] == "sapi_k6" else 1
        modes = saved["modes"] if k > 1 else saved["pred"][:, None]
        probs = saved["mode_probs"] if k > 1 else None
        assert modes.shape[1] == entry["multimodal"]["k"] == k
        if k > 1:  # the paper's columns score the most probable mode
            assert np.array_equal(saved["pred"], modes[np.arange(len(modes)), probs.argmax(1)])
        multi = multimodal_metrics(modes, probs, saved["gt"])
        for key in MULTIMODAL_KEYS:
            assert entry["multimodal"][key] == pytest.approx(multi[key], rel=1e-9), key
        if k == 1:  # single-mode models: the K = 1 columns repeat the paper's
            assert multi["min_ade_k"] == pytest.approx(again["ade_6s"])
            assert multi["brier_min_fde_k"] == pytest.approx(again["fde_6s"])
        table_rows = [ln for ln in markdown.splitlines() if ln.startswith("|")]  # no warnings
        mm_row = [ln for ln in table_rows if f"`{entry['label']}`" in ln][1]
        assert f"| {k} | {multi['min_ade_k']:.2f} | {multi['min_fde_k']:.2f} |" in mm_row
        assert entry["per_step_error_m"] == pytest.approx(
            per_step_errors(saved["pred"], saved["gt"]).tolist()
        )
        row = next(ln for ln in table_rows if f"`{entry['label']}`" in ln)
        assert f"{again['ade_6s']:.2f}" in row and f"{again['fde_4s']:.2f}" in row
        for grouping, groups in entry["breakdown"].items():
            assert sum(g["count"] for g in groups.values()) == again["count"], grouping
        assert entry["samples_per_s"] > 0
    assert "1.84" in markdown and "4.68" in markdown  # the paper's Table I, quoted


def test_figures_are_valid_pngs_of_the_expected_size(report):
    out, results = report
    chart = cv2.imread(str(out / "error_vs_step.png"))
    assert chart is not None and chart.shape == (550, 900, 3)
    assert results["renders"], "no example picked from the tiny test split"
    for kind, render in results["renders"].items():
        assert kind in EXAMPLE_KINDS
        image = cv2.imread(str(out / render["file"]))
        assert image is not None and image.shape == (*ViewConfig().image_hw, 3)
        assert render["background"] == "tracks"  # the fixture keeps its tracks folder
        assert render["model"] == "k6-tiny"  # a multi-modal model is what the renders show


def test_missing_checkpoint_is_a_config_error_naming_it(runs, tiny_dataset, tmp_path):
    run = tmp_path / "half-run"
    run.mkdir()
    shutil.copy(runs["cv"] / "config.json", run / "config.json")
    with pytest.raises(ConfigError, match=r"half-run/checkpoint_best\.pt"):
        predict_split(run, tiny_dataset)
    with pytest.raises(ConfigError, match="no-such-run"):
        predict_split(tmp_path / "no-such-run", tiny_dataset)


def test_raster_size_mismatch_is_a_config_error(tiny_dataset, tmp_path):
    model = create_model("constant_velocity", raster_hw=(64, 32))
    save_checkpoint(
        tmp_path / "small" / "checkpoint_best.pt",
        model=model,
        optimizer=None,
        scheduler_state={},
        step=0,
        epoch=0,
        config={"model": model.config},
        best_metric=0.0,
    )
    (tmp_path / "small" / "config.json").write_text(json.dumps({"model": model.config}))
    with pytest.raises(ConfigError, match="64x32"):
        predict_split(tmp_path / "small", tiny_dataset)


def test_failed_report_leaves_the_old_one_and_no_half_one(
    runs, tiny_dataset, tmp_path, monkeypatch
):
    out = tmp_path / "report"
    write_report([runs["cv"]], tiny_dataset, out, device="cpu", renders=False)
    old = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}

    def broken(_results):
        raise RuntimeError("disk full")

    monkeypatch.setattr("sapi_sumo.report.build.results_markdown", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        write_report([runs["cv"]], tiny_dataset, out, device="cpu", renders=False, overwrite=True)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # nothing beside it
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]  # no staging folder left


def test_renders_fall_back_to_rasters_without_tracks(runs, tiny_dataset, tmp_path):
    data = tmp_path / "no-tracks"
    shutil.copytree(tiny_dataset, data, ignore=shutil.ignore_patterns("tracks"))
    results = write_report([runs["cv"]], data, tmp_path / "report", device="cpu")
    assert results["renders"]
    for render in results["renders"].values():
        assert render["background"] == "raster"
        image = cv2.imread(str(tmp_path / "report" / render["file"]))
        assert image is not None and image.shape == (*ViewConfig().image_hw, 3)
        assert (tmp_path / "report" / render["animation"]).stat().st_size > 0


def test_render_scenario_draws_every_trajectory():
    future = np.stack([np.zeros(15), np.arange(1, 16) * 2.0], axis=1)
    image = render_scenario(
        origin_xy_m=(0.0, 0.0),
        heading_rad=0.0,
        history_xy_m=np.stack([np.zeros(12), np.arange(-11, 1) * 2.0], axis=1),
        future_xy_m=future,
        pred_xy_m=future + [5.0, 0.0],
        cv_xy_m=future - [5.0, 0.0],
        title="straight",
    )
    view = ViewConfig()
    assert image.shape == (*view.image_hw, 3) and image.dtype == np.uint8
    u, v = np.rint(view.to_px(np.array([[5.0, 20.0], [0.0, 20.0]]))).astype(int).T
    v = v + view.header_px
    assert tuple(image[v[0], u[0]]) == (200, 0, 200)  # prediction: magenta
    assert tuple(image[v[1], u[1]]) == (40, 170, 40)  # true future: green


def test_render_scenario_draws_every_mode_with_its_probability():
    history = np.stack([np.zeros(12), np.arange(-11, 1) * 2.0], axis=1)
    future = np.stack([np.zeros(15), np.arange(1, 16) * 2.0], axis=1)
    right = np.stack([np.arange(1, 16) * 2.0, np.zeros(15) + 1.0], axis=1)  # a right turn
    modes, probs = np.stack([future, right]), np.array([0.8, 0.2])
    common = dict(
        origin_xy_m=(0.0, 0.0), heading_rad=0.0, history_xy_m=history, future_xy_m=future,
        pred_xy_m=future, cv_xy_m=None, title="modes",
    )  # fmt: skip
    with_modes = render_scenario(**common, modes_xy_m=modes, mode_probs=probs)
    without = render_scenario(**common)
    view = ViewConfig()
    u, v = np.rint(view.to_px(np.array([15.0, 1.0]))).astype(int)
    b, g, r = with_modes[v + view.header_px, u].astype(int)
    assert r > g + 40 and b > g + 40  # a magenta tint: the less probable mode's line
    assert tuple(without[v + view.header_px, u]) != (b, g, r)
    # its probability is written at its end: text pixels appear there only with the modes
    eu, ev = np.rint(view.to_px(right[-1])).astype(int)
    patch = (slice(ev + view.header_px - 8, ev + view.header_px + 8), slice(eu + 4, eu + 40))
    assert (with_modes[patch] != without[patch]).any()


def _meta(rows: list[tuple[str, float, bool, bool]]) -> dict[str, np.ndarray]:
    movement, speed, lane_change, stops = zip(*rows, strict=True)
    return {
        "movement": np.array(movement),
        "speed_mps": np.array(speed, dtype=np.float32),
        "lane_change_future": np.array(lane_change),
        "stops_future": np.array(stops),
    }


def test_pick_examples_choose_by_simulator_labels():
    meta = _meta(
        [
            ("straight", 10.0, False, True),  # 0 stops: not "straight"
            ("straight", 0.5, False, False),  # 1 standing: not "straight"
            ("straight", 9.0, False, False),  # 2 straight
            ("left", 1.0, False, False),  # 3 turning but standing
            ("right", 7.0, False, False),  # 4 turning
            ("none", 8.0, True, False),  # 5 lane change
            ("none", 2.0, False, True),  # 6 stops but slow
        ]
    )
    assert pick_examples(meta) == {"straight": 2, "turning": 4, "lane_change": 5, "stopping": 0}
    assert pick_examples(_meta([("none", 1.0, False, False)])) == {}


def test_pick_examples_on_the_real_test_split(report):
    out, results = report
    saved = np.load(out / results["models"][0]["predictions_file"])
    info = open_dataset(Path(results["dataset"]["path"]))
    table = read_split_table(
        info, "test", ["movement", "speed_mps", "lane_change_future", "stops_future"]
    )
    meta = {name: np.asarray(table.column(name).to_pylist()) for name in table.column_names}
    picked = pick_examples(meta, future_xy_m=saved["gt"])
    for kind, index in picked.items():
        moving = meta["speed_mps"][index] > MOVING_MPS
        if kind == "straight":
            assert meta["movement"][index] == "straight" and moving
            assert not meta["stops_future"][index] and not meta["lane_change_future"][index]
        elif kind == "turning":
            assert meta["movement"][index] in ("left", "right") and moving
        elif kind == "lane_change":
            assert meta["lane_change_future"][index]
        else:
            assert meta["stops_future"][index] and moving
    assert {k: v["index"] for k, v in results["renders"].items()} == picked


def test_expand_runs_skips_folders_without_config(runs, tmp_path):
    (tmp_path / "notes").mkdir()
    for name in ("cv-tiny", "sapi-tiny"):
        shutil.copytree(runs["cv" if name.startswith("cv") else "sapi"], tmp_path / name)
    found = expand_runs([str(tmp_path / "*")])
    assert [p.name for p in found] == ["cv-tiny", "sapi-tiny"]
    with pytest.raises(ConfigError, match="no run folder"):
        expand_runs([str(tmp_path / "notes"), str(tmp_path / "nothing-*")])


def test_predict_split_keeps_split_order(runs, tiny_dataset):
    preds = predict_split(runs["cv"], tiny_dataset, batch_size=7)
    again = predict_split(runs["cv"], tiny_dataset, batch_size=64)
    assert np.array_equal(preds["sample_id"], again["sample_id"])
    assert np.allclose(preds["pred"], again["pred"])
    assert torch.from_numpy(preds["gt"]).isfinite().all()
    # the renders' dashed comparison line is the same extrapolation as the model
    assert np.allclose(preds["pred"], constant_velocity_xy(preds["history"]), atol=1e-4)


def test_export_writes_a_parity_checked_onnx_into_the_run(runs, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    from sapi_sumo.cli import main as cli

    run = tmp_path / "sapi"
    shutil.copytree(runs["sapi"], run)
    assert cli(["export", "--run", str(run)]) == 0
    out = capsys.readouterr().out
    assert (run / "model.onnx").is_file() and "max |onnx - torch|" in out and "ms" in out
    assert cli(["export", "--run", str(run)]) == 2  # exists: only with --overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert cli(["export", "--run", str(run), "--overwrite"]) == 0
