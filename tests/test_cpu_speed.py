"""benchmarks/cpu_speed.py: the convolution floor has the model's multiply-accumulates."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize("model_gmac", [0.5, 24.17, 36.6, 85.1, 175.6])
def test_floor_convolutions_have_the_models_macs(benchmark_script, model_gmac):
    speed = benchmark_script("cpu_speed")
    height, width = 384, 1248
    outputs = speed.floor_convolutions(int(model_gmac * 1e9), height, width)
    per_channel = (height // 4) * (width // 4) * speed.FLOOR_CHANNELS * 9
    floor = sum(outputs) * per_channel
    assert abs(floor - model_gmac * 1e9) <= speed.FLOOR_CHANNEL_STEP / 2 * per_channel  # not whole convolutions
    assert all(0 < out <= speed.FLOOR_CHANNELS and out % speed.FLOOR_CHANNEL_STEP == 0 for out in outputs)
    assert outputs[:-1] == [speed.FLOOR_CHANNELS] * (len(outputs) - 1)
