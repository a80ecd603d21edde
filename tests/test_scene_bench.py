"""Rasteriser benchmark helper on a short real libsumo run."""

from scene_nets import busy_four_leg_net

from sapi_sumo.scene.bench import benchmark_rasteriser, simulate_states


def test_simulate_and_benchmark(tmp_path):
    net = busy_four_leg_net(tmp_path)
    states = simulate_states(net, n_steps=4, seed=3, warmup_s=30.0)
    assert len(states) == 4 and len(states[-1]["x_m"]) > 5
    assert set(states[-1]["vclass"]) <= {"passenger", "delivery", "truck", "bus", "motorcycle"}
    result = benchmark_rasteriser(net, n_frames=50, states=states)
    assert result["frames"] >= 1 and result["fps_warm"] > 0 and result["fps_cold"] > 0
