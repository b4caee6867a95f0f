"""Memory propagates forward without BPTT (issue 3): a bit seen once is read back 16 steps later."""

import pytest

from sb3_aerr.bench.memory_probe import probe_accuracy, train_representation


@pytest.mark.timeout(600)
def test_bit_is_read_back_16_steps_later():
    """
    The lags reach 8 steps back, so at t = 16 the bit must have been carried by refreshed
    latents at least twice. An untrained encoder (the control) loses it in the noise.
    """
    untrained = probe_accuracy(train_representation(gradient_steps=0), delays=(16,))
    trained = probe_accuracy(train_representation(gradient_steps=2000), delays=(16,))
    assert trained[16] >= 0.95, trained
    assert untrained[16] < 0.85, untrained
