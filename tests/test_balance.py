"""Class balancing: eq. 4.4 weights, median frequency, table 4.3 subsampling, profile sections."""

from __future__ import annotations

import numpy as np
import pytest

from edgeseg.config import load_profile
from edgeseg.config.data import BalanceConfig
from edgeseg.data.balance import (
    THESIS_BALANCED_FREQUENCIES,
    THESIS_TRAIN_FREQUENCIES,
    check_balance_config,
    inverse_frequency_weights,
    keep_fractions_for_target,
    loss_class_weights,
    median_frequency_weights,
    subsample_ignore,
    weighted_log_loss,
)
from edgeseg.data.statistics import class_frequencies, class_pixel_counts, frequency_table
from edgeseg.errors import ConfigError, InputError


def _labels() -> np.ndarray:
    labels = np.zeros((2, 20, 30), np.uint8)   # class 0 dominates
    labels[:, :4, :5] = 1
    labels[0, 10, 10] = 2                       # a single pixel of class 2
    labels[1, -1, :] = 255                      # ignored
    return labels


def test_inverse_frequency_weights_make_every_present_class_count_equally() -> None:
    labels = _labels()
    w = inverse_frequency_weights(labels, 4)
    counts = class_pixel_counts(labels, 4)
    assert w[3] == 0.0 and w.dtype == np.float32
    contribution = w * counts
    present = counts > 0
    assert np.allclose(contribution[present], counts.sum())  # Σ_n w_{l_n} = N per class
    assert w[2] == pytest.approx(counts.sum())               # one pixel: weight N (eq. 4.4)
    assert inverse_frequency_weights(labels, 4, max_weight=10.0).max() == 10.0


def test_weighted_loss_matches_eq_4_4() -> None:
    rng = np.random.default_rng(0)
    labels = _labels()[0]
    logits = rng.normal(size=(4, 20, 30))
    log_p = logits - np.log(np.exp(logits).sum(axis=0, keepdims=True))
    w = inverse_frequency_weights(labels, 4)
    valid = labels != 255
    expected = -np.mean([w[labels[i, j]] * log_p[labels[i, j], i, j]
                         for i, j in zip(*np.nonzero(valid))])
    assert weighted_log_loss(log_p, labels, w) == pytest.approx(expected)
    assert weighted_log_loss(log_p, np.full_like(labels, 255), w) == 0.0


def test_median_frequency_weights() -> None:
    # Class 0 in every image at 80 %, class 1 in half the images at 20 %, class 2 never.
    pixels = np.array([[80, 20, 0], [100, 0, 0]])
    w = median_frequency_weights(pixels)
    freq0, freq1 = 180 / 200, 20 / 100
    median = np.median([freq0, freq1])
    assert w == pytest.approx([median / freq0, median / freq1, 0.0])
    with pytest.raises(InputError):
        median_frequency_weights(np.array([1, 2, 3]))


def test_keep_fractions_reproduce_thesis_table_4_3() -> None:
    keep = keep_fractions_for_target(THESIS_TRAIN_FREQUENCIES, THESIS_BALANCED_FREQUENCIES)
    assert keep.max() == pytest.approx(1.0)
    after = class_frequencies(np.asarray(THESIS_TRAIN_FREQUENCIES) * keep)
    assert after == pytest.approx(THESIS_BALANCED_FREQUENCIES, abs=0.002)
    # The profile's rounded defaults land close to table 4.3 as well.
    default = np.asarray(BalanceConfig().keep_fractions)
    assert np.abs(default - keep).max() < 0.07


def test_subsampling_hits_the_keep_fractions() -> None:
    labels = np.repeat(np.arange(3, dtype=np.uint8), 20000).reshape(300, 200)
    labels[0, :50] = 255
    out = subsample_ignore(labels, (0.2, 1.0, 0.5), np.random.default_rng(0))
    kept = [np.mean(out[labels == c] == c) for c in range(3)]
    assert kept == pytest.approx([0.2, 1.0, 0.5], abs=0.01)
    assert np.all(out[labels == 255] == 255) and np.all((out == labels) | (out == 255))
    assert np.array_equal(out, subsample_ignore(labels, (0.2, 1.0, 0.5), np.random.default_rng(0)))


def test_profile_chooses_the_method() -> None:
    labels = _labels()
    assert loss_class_weights(labels, BalanceConfig(method="ignore_subsample"), 4) is None
    assert loss_class_weights(labels, BalanceConfig(method="none"), 4) is None
    w = loss_class_weights(labels, BalanceConfig(method="inverse_frequency"), 4)
    assert np.allclose(w, inverse_frequency_weights(labels, 4))
    pixels = np.array([[80, 20, 0, 0], [100, 0, 0, 0]])
    w = loss_class_weights(labels, BalanceConfig(method="median_frequency"), 4,
                           dataset_class_pixels=pixels)
    assert np.allclose(w, median_frequency_weights(pixels))
    with pytest.raises(InputError):
        loss_class_weights(labels, BalanceConfig(method="median_frequency"), 4)
    profile = load_profile("thesis", ["balance.method=inverse_frequency"])
    assert profile.balance.method == "inverse_frequency"
    with pytest.raises(ConfigError, match="balance.method: expected one of"):
        load_profile("thesis", ["balance.method=sometimes"])
    with pytest.raises(ConfigError, match=r"balance.keep_fractions\[1\]"):
        load_profile("thesis", ["balance.keep_fractions=[0.2, 1.5, 1, 1, 1, 0.1]"])
    with pytest.raises(ConfigError, match="expected 6 fractions"):
        check_balance_config(BalanceConfig(keep_fractions=(0.5, 0.5)), 6)
    with pytest.raises(ConfigError, match="augment.scale_range"):
        load_profile("tiny", ["augment.scale_range=[1.5, 1.0]"])
    with pytest.raises(ConfigError, match="data.resolution"):
        load_profile("tiny", ["data.resolution=[4, 4]"])
    with pytest.raises(ConfigError, match="augment.crop_sise: unknown key"):
        load_profile("tiny", ["augment.crop_sise=[10, 10]"])


def test_counts_and_frequency_table() -> None:
    counts = class_pixel_counts(_labels(), 4)
    assert counts.tolist() == [1200 - 40 - 1 - 30, 40, 1, 0]
    with pytest.raises(InputError, match="expected values in 0..3 or 255, got \\[7\\]"):
        class_pixel_counts(np.array([[0, 7]], np.uint8), 4)
    table = frequency_table(["a", "b"], {"train": np.array([3, 1]), "test": np.array([1, 1])})
    assert "| a | 75.0 | 50.0 |" in table and "| b | 25.0 | 50.0 |" in table
