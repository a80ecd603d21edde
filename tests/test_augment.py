"""Training augmentations ([train.augment]): each one on hand-made tensors, determinism, config."""

from __future__ import annotations

import math

import pytest
import torch

from sapi_sumo.config import ConfigError, load_profile
from sapi_sumo.learn.augment import PARKED_VALUE, AugmentConfig, augment_batch, augmented
from sapi_sumo.learn.train_config import train_config_from_profile

RES = 1.2
H, W, M = 96, 48, 12


def _batch(b: int = 4) -> dict[str, torch.Tensor]:
    """A straight lane up the middle (LRA), a moving box ahead (value 40) and a parked box
    off the lane (161); the target drives up the lane at 5 m/s."""
    raster = torch.zeros(b, M, 2, H, W, dtype=torch.uint8)
    raster[:, :, 0, :, 22:26] = 255
    raster[:, :, 1, 40:44, 23:25] = 40
    raster[:, :, 1, 60:64, 30:32] = PARKED_VALUE
    t = torch.arange(M, dtype=torch.float32) - (M - 1)
    history = torch.stack([torch.zeros(M), 2.0 * t], -1).expand(b, M, 2).clone()
    future = torch.stack([torch.zeros(15), 2.0 * torch.arange(1, 16.0)], -1).expand(b, 15, 2)
    return {
        "raster": raster,
        "history": history,
        "future": future.clone(),
        "index": torch.arange(b),
    }


def _run(config: AugmentConfig, batch=None, step: int = 0) -> dict[str, torch.Tensor]:
    return augment_batch(batch or _batch(), config, metres_per_px=RES, seed=1, step=step)


def test_off_by_default_and_the_batch_is_never_changed_in_place():
    batch = _batch()
    same = _run(AugmentConfig(), batch)
    assert not AugmentConfig().active and same["raster"] is batch["raster"]
    before = batch["raster"].clone()
    _run(AugmentConfig(lra_cut=1, jitter=1, box_size=1, drop_parked=1, add_parked=1), batch)
    assert torch.equal(batch["raster"], before)


def test_the_same_seed_and_step_give_the_same_batch_another_step_another():
    config = AugmentConfig(lra_cut=0.5, jitter=0.5, box_size=0.5, add_parked=0.5)
    a, b, c = _run(config), _run(config), _run(config, step=1)
    assert all(torch.equal(a[k], b[k]) for k in ("raster", "history", "future"))
    assert not torch.equal(a["history"], c["history"])
    looped = list(augmented([_batch(), _batch()], config, metres_per_px=RES, seed=1, first_step=0))
    assert torch.equal(looped[0]["raster"], a["raster"])
    assert torch.equal(looped[1]["raster"], c["raster"])


def test_lra_cut_ends_the_lra_ahead_and_further_ahead_in_earlier_frames():
    out = _run(AugmentConfig(lra_cut=1, lra_cut_min_m=30, lra_cut_max_m=30))
    lra = out["raster"][:, :, 0]
    last_rows = lra[0, -1].amax(dim=1).nonzero()[:, 0]
    assert H - int(last_rows.min()) == round(30 / RES)  # 30 m ahead of the last position
    first_rows = lra[0, 0].amax(dim=1).nonzero()[:, 0]
    assert H - int(first_rows.min()) == round(52 / RES)  # 22 m driven since step 0
    assert torch.equal(out["raster"][:, :, 1], _batch()["raster"][:, :, 1])  # traffic kept


def test_position_jitter_keeps_the_origin_and_heading_jitter_turns_everything_together():
    base = _batch()
    moved = _run(AugmentConfig(jitter=1, jitter_xy_m=0.3, jitter_heading_rad=0.0))
    assert torch.equal(moved["history"][:, -1], base["history"][:, -1])
    assert 0.1 < float((moved["history"] - base["history"]).std()) < 0.5
    assert torch.equal(moved["raster"], base["raster"])
    turned = _run(AugmentConfig(jitter=1, jitter_xy_m=0.0, jitter_heading_rad=0.2))
    norm = base["future"].norm(dim=-1)
    assert torch.allclose(turned["future"].norm(dim=-1), norm, atol=1e-4)
    angle = torch.atan2(turned["future"][:, -1, 0], turned["future"][:, -1, 1])
    assert float(angle.abs().max()) > 0.01
    lit = (turned["raster"][:, :, 0] > 0).sum(dim=(-1, -2)).float()
    assert float(lit.min()) > 0.5 * float((base["raster"][:, :, 0] > 0).sum(dim=(-1, -2)).min())
    # a lane turned by a small angle at the target stays at the target
    assert bool((turned["raster"][:, -1, 0, -1, 20:28] > 0).any(dim=-1).all())


def test_a_turned_frame_moves_its_pixels_as_the_trajectories_turn():
    batch = _batch(8)
    batch["raster"][:] = 0
    batch["raster"][:, :, 1, H - 25, W // 2] = 90  # one pixel 30 m ahead (centre 29.4 m)
    out = _run(AugmentConfig(jitter=1, jitter_xy_m=0.0, jitter_heading_rad=0.3), batch)
    end = out["future"][:, -1]  # (0, 30 m) turned by the last frame's angle
    angle = torch.atan2(-end[:, 0], end[:, 1])  # counter-clockwise from forward
    for i in range(8):
        rows, cols = (out["raster"][i, -1, 1] == 90).nonzero(as_tuple=True)
        assert len(rows) == 1
        x = (float(cols[0]) + 0.5 - W / 2) * RES
        y = (H - float(rows[0]) - 0.5) * RES
        a = float(angle[i])
        want = (-(H - (H - 25) - 0.5) * RES * math.sin(a), (25 - 0.5) * RES * math.cos(a))
        assert abs(x - want[0]) <= RES and abs(y - want[1]) <= RES


def test_box_size_changes_values_as_a_size_change_would_and_may_grow_boxes():
    out = _run(AugmentConfig(box_size=1, box_size_sigma=0.5), _batch(16))
    traffic = out["raster"][:, :, 1]
    assert int((traffic[:, :, :30] > 0).sum()) == 0  # nothing appears far from the boxes
    assert bool((traffic == PARKED_VALUE).any())  # speed 0: the value does not depend on size
    values = set(traffic[:, -1, 41, 23].tolist())
    assert len(values) > 1 and all(v > 0 for v in values)
    grown = (traffic[:, -1] > 0).sum(dim=(-1, -2))
    assert int(grown.max()) > 16 and int(grown.min()) == 16  # 8 + 8 pixels, some grown


def test_drop_parked_removes_stationary_boxes_off_the_lra_only():
    out = _run(AugmentConfig(drop_parked=1))
    traffic = out["raster"][:, :, 1]
    assert not bool((traffic == PARKED_VALUE).any())
    assert bool((traffic == 40).all(dim=0)[:, 40:44, 23:25].all())


def test_add_parked_puts_cars_next_to_the_lane_fixed_in_the_world():
    out = _run(AugmentConfig(add_parked=1, add_parked_max=1))
    traffic, lra = out["raster"][:, :, 1], out["raster"][:, :, 0]
    added = (traffic == PARKED_VALUE) & (_batch()["raster"][:, :, 1] != PARKED_VALUE)
    assert bool(added[:, -1].flatten(1).any(dim=1).all())  # every sample got one
    assert not bool((added & (lra > 0)).any())  # beside the lane, never on it
    cols = added[:, -1].any(dim=1).float().argmax(dim=1)
    assert bool(((cols - 24).abs() <= 8).all())  # within 3 px of the lane
    # the target drives 2 m a step up the lane: the car comes 2 m (1.67 px) closer per step
    rows = [float(added[0, t].nonzero()[:, 0].float().mean()) for t in (0, 11)]
    assert rows[0] < rows[1] and math.isclose(rows[1] - rows[0], 22 / RES, abs_tol=1.5)


def test_the_profile_table_builds_the_config_and_rejects_bad_values():
    profile = load_profile("tiny", ["--train.augment.lra_cut=0.4"])
    config, _ = train_config_from_profile(profile)
    assert config.augment.lra_cut == 0.4 and config.augment.active
    with pytest.raises(ConfigError, match="augment.jitter"):
        train_config_from_profile(load_profile("tiny", ["--train.augment.jitter=2"]))
    with pytest.raises(ConfigError, match="augment.typo"):
        train_config_from_profile(load_profile("tiny", ["--train.augment.typo=1"]))
