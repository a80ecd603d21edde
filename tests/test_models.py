"""Model zoo: every registered model runs forward and backward; SAPI's size; the contract."""

from __future__ import annotations

import json

import pytest
import torch

from sapi_sumo.models.multimodal import ModalPrediction, as_modes, most_probable
from sapi_sumo.models.registry import count_parameters, create_model, model_names, model_summary

M, N = 12, 15
SMALL_HW = (32, 16)
DEFAULT_HW = (96, 48)


def _inputs(batch: int, hw: tuple[int, int], seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    raster = torch.randint(0, 256, (batch, M, 2, *hw), dtype=torch.uint8, generator=gen)
    history = torch.cumsum(torch.randn(batch, M, 2, generator=gen), dim=1)  # (B, M, 2)
    history = history - history[:, -1:]  # frame of the last step: history[:, -1] == 0
    return raster, history


CASES = [(name, SMALL_HW) for name in model_names()] + [("sapi", DEFAULT_HW)]


@pytest.mark.parametrize(("name", "hw"), CASES, ids=[f"{n}-{h}x{w}" for n, (h, w) in CASES])
def test_forward_backward(name: str, hw: tuple[int, int]) -> None:
    torch.manual_seed(0)
    model = create_model(name, raster_hw=hw)
    raster, history = _inputs(2, hw)
    output = model(raster, history)
    k = model.num_modes
    assert isinstance(output, ModalPrediction) is (k > 1)
    out, probs = as_modes(output)  # (B, K, N, 2), (B, K)
    assert out.shape == (2, k, N, 2) and probs.shape == (2, k)
    assert torch.allclose(probs.sum(-1), torch.ones(2))
    assert out.dtype == torch.float32
    assert torch.isfinite(out).all()
    if not model.requires_training:
        assert count_parameters(model) == 0
        return
    (out.pow(2).mean() + probs.log().mean()).backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert any(g.abs().sum() > 0 for g in grads)


def test_sapi_parameter_count_matches_paper() -> None:
    paper = 5_000_329
    count = count_parameters(create_model("sapi", raster_hw=DEFAULT_HW))
    assert abs(count - paper) <= 0.02 * paper, count


@pytest.mark.parametrize(("ablation", "removed"), [("sapi_no_lra", 0), ("sapi_no_traffic", 1)])
def test_ablation_ignores_its_removed_channel(ablation: str, removed: int) -> None:
    torch.manual_seed(0)
    model = create_model(ablation, raster_hw=SMALL_HW).eval()
    raster, history = _inputs(2, SMALL_HW)
    changed = raster.clone()
    changed[:, :, removed] = 255 - changed[:, :, removed]
    kept = changed.clone()
    kept[:, :, 1 - removed] = 255 - kept[:, :, 1 - removed]
    with torch.no_grad():
        base = model(raster, history)
        assert torch.equal(base, model(changed, history))
        assert not torch.allclose(base, model(kept, history))


def test_unknown_name_lists_known_names() -> None:
    with pytest.raises(ValueError, match="unknown model 'sapi2'") as info:
        create_model("sapi2")
    for name in model_names():
        assert name in str(info.value)


def test_constant_velocity_continues_a_straight_line() -> None:
    model = create_model("constant_velocity", raster_hw=SMALL_HW)
    step = torch.tensor([0.3, 4.0])  # metres per 0.4 s step
    history = (torch.arange(-M + 1, 1, dtype=torch.float32)[:, None] * step)[None]  # (1, M, 2)
    raster = torch.zeros(1, M, 2, *SMALL_HW, dtype=torch.uint8)
    expected = (torch.arange(1, N + 1, dtype=torch.float32)[:, None] * step)[None]  # (1, N, 2)
    torch.testing.assert_close(model(raster, history), expected)


def test_constant_velocity_averages_the_last_steps() -> None:
    model = create_model("constant_velocity", raster_hw=SMALL_HW, velocity_steps=2)
    history = torch.zeros(1, M, 2)
    history[0, -3] = torch.tensor([0.0, -6.0])  # 6 m over the last two steps: 3 m per step
    raster = torch.zeros(1, M, 2, *SMALL_HW, dtype=torch.uint8)
    torch.testing.assert_close(model(raster, history)[0, -1], torch.tensor([0.0, 3.0 * N]))


@pytest.mark.parametrize("name", model_names())
def test_raster_of_another_size_is_rejected(name: str) -> None:
    model = create_model(name, raster_hw=SMALL_HW)
    raster, history = _inputs(1, (48, 24))
    with pytest.raises(ValueError, match=r"raster must be \(B, 12, 2, 32, 16\)"):
        model(raster, history)


def test_history_of_wrong_length_is_rejected() -> None:
    model = create_model("lstm", raster_hw=SMALL_HW)
    raster, history = _inputs(1, SMALL_HW)
    with pytest.raises(ValueError, match="history must be"):
        model(raster, history[:, 1:])


def test_config_round_trips_through_json() -> None:
    model = create_model("sapi_no_lra", raster_hw=SMALL_HW, gru_hidden=32)
    config = json.loads(json.dumps(model.config))
    assert config["name"] == "sapi_no_lra"
    assert config["raster_hw"] == list(SMALL_HW)
    rebuilt = create_model(**config)
    rebuilt.load_state_dict(model.state_dict())  # same architecture, strict load
    assert rebuilt.config == model.config


def test_requires_training_flags() -> None:
    flags = {
        name: create_model(name, raster_hw=SMALL_HW).requires_training for name in model_names()
    }
    assert flags.pop("constant_velocity") is False
    assert all(flags.values())


def test_model_summary_lists_layers_and_total() -> None:
    text = model_summary("sapi", DEFAULT_HW)
    total = count_parameters(create_model("sapi", raster_hw=DEFAULT_HW))
    assert f"total parameters: {total:,}" in text
    for layer in ("conv3d", "pool3d", "conv2d", "lstm", "conv1d_a", "refiner_w1", "gru", "output"):
        assert layer in text
    assert "(1, 16, 24, 12)" in text  # conv2d output shape at 96 x 48


@pytest.mark.parametrize("name", ["sapi", "sapi_no_lra", "sapi_no_traffic"])
def test_folded_scene_encoder_equals_the_conv3d(name: str) -> None:
    """The CPU path (Conv3d run as a 2-D convolution, 1/255 folded into the weights) computes
    the paper's Conv3d -> AvgPool3d path: CI has no GPU, so compare both here."""
    torch.manual_seed(0)
    model = create_model(name).eval()
    raster = torch.randint(0, 256, (3, 12, 2, 96, 48), dtype=torch.uint8)
    history = torch.randn(3, 12, 2) * 5
    with torch.no_grad():
        model.fold_conv3d = True
        folded = model(raster, history)
        model.fold_conv3d = False
        plain = model(raster, history)
    assert torch.allclose(folded, plain, atol=1e-4, rtol=1e-4)
    assert folded.abs().max() > 0  # not trivially equal


@pytest.mark.parametrize("name", ["sapi", "lstm", "constant_velocity"])
def test_onnx_export_matches_pytorch(name: str, tmp_path) -> None:
    pytest.importorskip("onnxruntime")
    from sapi_sumo.learn.export import (
        PARITY_TOLERANCE_M,
        example_inputs,
        export_onnx,
        onnx_session,
        parity_max_abs_m,
    )

    torch.manual_seed(0)
    model = create_model(name).eval()
    path = export_onnx(model, tmp_path / f"{name}.onnx")
    assert parity_max_abs_m(model, path) < PARITY_TOLERANCE_M
    session = onnx_session(path)  # the batch axis is dynamic: 5 samples in, 5 futures out
    raster, history = example_inputs(model, 5)
    (future,) = session.run(None, {"raster": raster.numpy(), "history": history.numpy()})
    assert future.shape == (5, 15, 2)
    if name == "sapi":
        assert model.fold_conv3d is None  # the export left the model as it was


def test_multimodal_sapi_keeps_the_papers_encoder() -> None:
    """sapi_k6 is SAPI with a K-mode head: the same layers up to the decoder's FC layers."""
    sapi = create_model("sapi", raster_hw=DEFAULT_HW)
    k6 = create_model("sapi_k6", raster_hw=DEFAULT_HW)
    assert k6.num_modes == 6 and k6.config["num_modes"] == 6
    heads = {"output.weight", "output.bias", "mode_logits.weight", "mode_logits.bias"}
    shared = {k: v.shape for k, v in sapi.state_dict().items() if not k.startswith("output.")}
    assert {k: v.shape for k, v in k6.state_dict().items() if k not in heads} == shared
    assert k6.output.out_features == 6 * N * 2 and k6.mode_logits.out_features == 6
    # the head adds (128 + 1) * (6 * 30 + 6) - (128 + 1) * 30 parameters to SAPI's
    assert count_parameters(k6) - count_parameters(sapi) == 129 * 186 - 129 * 30


def test_most_probable_mode_is_the_one_of_highest_logit() -> None:
    xy = torch.arange(2 * 3 * N * 2, dtype=torch.float32).view(2, 3, N, 2)
    logits = torch.tensor([[0.1, 2.0, -1.0], [5.0, 0.0, 4.9]])
    best = most_probable(ModalPrediction(xy, logits))
    assert torch.equal(best[0], xy[0, 1]) and torch.equal(best[1], xy[1, 0])
    single = torch.randn(2, N, 2)
    assert torch.equal(most_probable(single), single)
    modes, probs = as_modes(single)
    assert torch.equal(modes[:, 0], single) and torch.equal(probs, torch.ones(2, 1))


def test_onnx_export_of_the_multimodal_sapi_keeps_its_modes(tmp_path) -> None:
    pytest.importorskip("onnxruntime")
    from sapi_sumo.learn.export import (
        PARITY_TOLERANCE_M,
        example_inputs,
        export_onnx,
        onnx_session,
        parity_max_abs_m,
    )

    torch.manual_seed(0)
    model = create_model("sapi_k6").eval()
    path = export_onnx(model, tmp_path / "sapi_k6.onnx")
    assert parity_max_abs_m(model, path) < PARITY_TOLERANCE_M  # both outputs
    session = onnx_session(path)
    assert [o.name for o in session.get_outputs()] == ["modes", "mode_logits"]
    raster, history = example_inputs(model, 5)
    modes, logits = session.run(None, {"raster": raster.numpy(), "history": history.numpy()})
    assert modes.shape == (5, 6, N, 2) and logits.shape == (5, 6)
