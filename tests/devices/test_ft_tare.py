"""The F/T tare on samples: the bias is the mean of the samples it averaged, they keep the old
bias and every later one is reduced by the new; a pending tare is joined, a cancelled one
leaves the old bias."""

import numpy as np
import pytest

from lumenforce.devices.ft_tare import FTTare
from lumenforce.devices.protocols import FTSample

RATE_HZ = 60.0
LOAD = np.array([0.05, -0.03, 0.12, 0.4, -0.2, 0.1])


def _samples(start: int, count: int, rng: np.random.Generator, load=LOAD) -> list[FTSample]:
    return [FTSample((start + k) / RATE_HZ, *(load + rng.normal(0.0, 0.01, 6)))
            for k in range(count)]


def test_the_bias_is_the_mean_of_the_averaged_samples_and_applies_after_them():
    rng = np.random.default_rng(3)
    tare = FTTare()
    assert tare.state().tared_unix_s is None and not any(tare.state().bias)
    before = tare.feed(_samples(0, 10, rng), unix_s=100.0)
    assert all(bias == (0.0,) * 6 for _, bias in before)  # untared: raw values, zero bias
    request = tare.begin(1.0)
    assert tare.begin(1.0) is request and tare.state().pending  # a second caller joins it
    batch = _samples(10, 90, rng)  # 1.5 s: the tare takes the first 61 (t span 1.0 s)
    out = tare.feed(batch, unix_s=101.5)
    assert request.done.is_set() and not tare.state().pending
    expected = np.mean([s.as_tuple() for s in batch[:61]], axis=0)
    assert np.allclose(request.bias, expected, rtol=0, atol=1e-15)
    assert tare.state().samples == 61 and tare.state().tared_unix_s == 101.5
    # the averaged samples kept the old (zero) bias, the later ones are reduced by the new
    assert all(bias == (0.0,) * 6 for _, bias in out[:61])
    later = np.array([s.as_tuple() for s, _ in out[61:]])
    raw_later = np.array([s.as_tuple() for s in batch[61:]])
    assert np.allclose(later, raw_later - expected, atol=1e-15)
    assert np.abs(later.mean(axis=0)).max() < 0.01  # an unloaded sensor now reads ~0
    assert all(np.allclose(bias, expected) for _, bias in out[61:])


def test_a_cancelled_tare_keeps_the_old_bias():
    rng = np.random.default_rng(4)
    tare = FTTare()
    first = tare.begin(0.5)
    tare.feed(_samples(0, 40, rng), unix_s=1.0)
    old = first.bias
    assert old is not None
    second = tare.begin(1.0)
    tare.feed(_samples(40, 10, rng, load=LOAD + 1.0), unix_s=2.0)  # not yet 1 s of samples
    tare.cancel(second, "no F/T samples for 2.0 s")
    assert second.done.is_set() and second.bias is None and "no F/T samples" in second.error
    assert tare.state().bias == old and not tare.state().pending


@pytest.mark.parametrize("duration_s", [0.0, -1.0, float("nan")])
def test_a_tare_needs_a_positive_duration(duration_s):
    with pytest.raises(ValueError, match="duration_s"):
        FTTare().begin(duration_s)
