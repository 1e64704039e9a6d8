import numpy as np
import pytest

from edgeseg.errors import InputError
from edgeseg.evaluation.metrics import (
    DEFAULT_TRIMAP_WIDTHS_PX,
    ConfusionAccumulator,
    confusion_matrix,
    scores_from_confusion,
    trimap_band,
)

sklearn_metrics = pytest.importorskip("sklearn.metrics")
NAMES = ("ground", "pallet", "person", "forklift", "marker", "void")


def _random_maps(seed, shape=(48, 64)):
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 6, shape).astype(np.uint8)
    labels[rng.random(shape) < 0.05] = 255
    predictions = labels.copy()
    flip = rng.random(shape) < 0.3
    predictions[flip] = rng.integers(0, 6, flip.sum())
    predictions[labels == 255] = rng.integers(0, 6, (labels == 255).sum())
    return labels, predictions


@pytest.mark.parametrize("seed", range(5))
def test_scores_match_scikit_learn(seed):
    labels, predictions = _random_maps(seed)
    confusion = confusion_matrix(labels, predictions, 6)
    keep = labels != 255
    y, p = labels[keep], predictions[keep]
    np.testing.assert_array_equal(confusion, sklearn_metrics.confusion_matrix(y, p, labels=range(6)))
    scores = scores_from_confusion(confusion, NAMES)
    assert scores["PA"] == pytest.approx(sklearn_metrics.accuracy_score(y, p))
    iu = sklearn_metrics.jaccard_score(y, p, labels=range(6), average=None)
    assert scores["mIU"] == pytest.approx(iu.mean())
    recall = sklearn_metrics.recall_score(y, p, labels=range(6), average=None)
    assert scores["mPA"] == pytest.approx(recall.mean())
    support = np.bincount(y, minlength=6)
    assert scores["fwIU"] == pytest.approx((support * iu).sum() / support.sum())
    fpr = [((p == i) & (y != i)).sum() / (y != i).sum() for i in range(6)]
    assert scores["mFP"] == pytest.approx(np.mean(fpr))
    assert scores["per_class"]["person"]["IU"] == pytest.approx(iu[2])


def test_absent_classes_follow_the_standard_miu_convention():
    # person (2) is predicted but absent from the ground truth: IU 0, part of the mean;
    # forklift, marker and void are absent from both: left out.
    labels = np.array([[0, 0, 1, 1, 1, 0]], np.uint8)
    predictions = np.array([[0, 1, 1, 1, 2, 0]], np.uint8)
    scores = scores_from_confusion(confusion_matrix(labels, predictions, 6), NAMES)
    assert scores["per_class"]["person"]["IU"] == 0.0
    assert scores["per_class"]["forklift"]["IU"] is None
    assert scores["mIU"] == pytest.approx((2 / 3 + 2 / 4 + 0.0) / 3)
    assert scores["mPA"] == pytest.approx((2 / 3 + 2 / 3) / 2)  # PA only where t_i > 0
    assert scores["per_class"]["person"]["PA"] is None


@pytest.mark.parametrize("seed", range(4))
def test_miu_with_an_absent_class_matches_scikit_learn_macro_jaccard(seed):
    labels, predictions = _random_maps(seed)
    absent = seed % 6
    labels[labels == absent] = (absent + 1) % 6  # the class never occurs in the ground truth
    keep = labels != 255
    y, p = labels[keep], predictions[keep]
    assert absent not in y and absent in p
    scores = scores_from_confusion(confusion_matrix(labels, predictions, 6), NAMES)
    assert scores["mIU"] == pytest.approx(sklearn_metrics.jaccard_score(y, p, average="macro"))
    assert scores["per_class"][NAMES[absent]]["IU"] == 0.0
    # A class absent from both the ground truth and the predictions stays out of the mean.
    p2 = np.where(p == absent, (absent + 2) % 6, p).astype(np.uint8)
    both = scores_from_confusion(confusion_matrix(y[None], p2[None], 6), NAMES)
    assert both["per_class"][NAMES[absent]]["IU"] is None
    assert both["mIU"] == pytest.approx(sklearn_metrics.jaccard_score(y, p2, average="macro"))


def test_trimap_band_width():
    labels = np.zeros((40, 40), np.uint8)
    labels[:, 20:] = 1
    band = trimap_band(labels, 10)
    columns = np.flatnonzero(band[0])
    # The boundary lies between columns 19 and 20; a 10 px band covers columns 15…24.
    assert columns.min() == 15 and columns.max() == 24 and band.all(axis=0)[columns].all()
    assert not trimap_band(np.zeros((5, 5), np.uint8), 10).any()


def test_accumulator_reports_trimap_curve():
    acc = ConfusionAccumulator(NAMES, trimap_widths_px=(4, 20))
    for seed in range(3):
        acc.add(*_random_maps(seed))
    scores = acc.scores()
    assert scores["frames"] == 3 and set(scores["trimap"]) == {"4", "20"}
    assert 0 < scores["trimap"]["4"]["mIU"] <= 1 and len(scores["confusion"]) == 6


def test_bad_labels_are_reported():
    with pytest.raises(InputError, match=r"expected labels in 0…5 or 255, got \[7\]"):
        confusion_matrix(np.array([[7]], np.uint8), np.array([[0]], np.uint8), 6)
    with pytest.raises(InputError, match="one shape"):
        confusion_matrix(np.zeros((2, 2), np.uint8), np.zeros((2, 3), np.uint8), 6)


def test_merged_accumulators_count_as_one_pass_even_from_read_only_arrays():
    # Two tiny frames, confusion by hand: frame 1 has (0→0) x2, (1→0), (1→1); frame 2 has
    # (0→1), (1→1) x2 and one ignored pixel.
    labels = [np.array([[0, 0], [1, 1]], np.uint8), np.array([[0, 1], [1, 255]], np.uint8)]
    guesses = [np.array([[0, 0], [0, 1]], np.uint8), np.array([[1, 1], [1, 0]], np.uint8)]
    parts = []
    for truth, guess in zip(labels, guesses):
        part = ConfusionAccumulator(("a", "b"), 255, (2,))
        part.add(truth, guess)
        part.full.setflags(write=False)  # as arrays arrive from another process
        parts.append(part)
    merged = ConfusionAccumulator(("a", "b"), 255, (2,))
    for part in parts:
        merged.merge(part)
    assert merged.full.tolist() == [[2, 1], [1, 3]] and merged.frames == 2
    whole = ConfusionAccumulator(("a", "b"), 255, (2,))
    for truth, guess in zip(labels, guesses):
        whole.add(truth, guess)
    assert merged.scores() == whole.scores()
    with pytest.raises(InputError, match="trimap widths"):
        merged.merge(ConfusionAccumulator(("a", "b"), 255, (4,)))


def test_out_of_range_predictions_and_labels_are_input_errors():
    labels = np.array([[0, 1], [2, 255]], np.uint8)
    assert confusion_matrix(labels, np.array([[0, 1], [2, 0]], np.uint8), 3).sum() == 3
    with pytest.raises(InputError, match=r"expected predictions in 0…2, got values up to 3"):
        confusion_matrix(labels, np.array([[0, 1], [3, 0]], np.uint8), 3)  # one past the end
    with pytest.raises(InputError, match=r"expected labels in 0…1 or 255, got \[2\]"):
        confusion_matrix(labels, np.zeros((2, 2), np.uint8), 2)


def test_per_class_false_positive_rates_and_a_single_pixel_class_by_hand():
    # 2 x 4 map, classes a, b, c. Truth a a a b / a a a a (b occurs in one pixel only);
    # predicted a b a b / a a c a. FPR_i = FP_i / (N - t_i): a: 0/1, b: 1/7, c: 1/8.
    labels = np.array([[0, 0, 0, 1], [0, 0, 0, 0]], np.uint8)
    guess = np.array([[0, 1, 0, 1], [0, 0, 2, 0]], np.uint8)
    scores = scores_from_confusion(confusion_matrix(labels, guess, 3), ("a", "b", "c"))
    per = scores["per_class"]
    assert [per[n]["FPR"] for n in "abc"] == pytest.approx([0.0, 1 / 7, 1 / 8])
    assert per["b"]["PA"] == 1.0 and per["b"]["pixels"] == 1  # one pixel is present
    assert scores["mPA"] == pytest.approx((5 / 7 + 1.0) / 2)
    # One class everywhere, predicted right: no negatives, so its FPR is undefined (None).
    alone = scores_from_confusion(confusion_matrix(np.zeros((2, 2), np.uint8),
                                                   np.zeros((2, 2), np.uint8), 3), ("a", "b", "c"))
    assert alone["per_class"]["a"]["FPR"] is None and alone["per_class"]["b"]["FPR"] == 0.0


def test_trimap_band_across_a_horizontal_boundary():
    # The boundary between rows 19 and 20: a 10 px band covers rows 15…24, every column.
    labels = np.zeros((40, 30), np.uint8)
    labels[20:, :] = 1
    band = trimap_band(labels, 10)
    rows = np.flatnonzero(band.any(axis=1))
    assert rows.tolist() == list(range(15, 25)) and band[rows].all()


def test_a_negative_ignore_index_as_torch_uses_it():
    # int64 labels with ignore_index -100 (torch's cross-entropy default): those pixels are
    # dropped, every other one counted (scikit-learn on the kept pixels is the reference).
    labels, predictions = _random_maps(7)
    labels = labels.astype(np.int64)
    labels[labels == 255] = -100
    keep = labels != -100
    expected = sklearn_metrics.confusion_matrix(labels[keep], predictions[keep], labels=range(6))
    np.testing.assert_array_equal(confusion_matrix(labels, predictions, 6, ignore_index=-100),
                                  expected)


def test_labels_above_a_small_ignore_index_are_errors_not_ignored():
    # ignore_index 5 with five classes 0…4: a 7 is a bad label, not an ignored pixel.
    with pytest.raises(InputError, match=r"expected labels in 0…4 or 5, got \[7\]"):
        confusion_matrix(np.array([[0, 7]], np.uint8), np.array([[0, 0]], np.uint8), 5,
                         ignore_index=5)


@pytest.mark.parametrize("shape", [(2, 1), (1, 2), (2, 3), (3, 2)])
def test_a_mask_of_another_shape_is_an_error_not_broadcast(shape):
    labels = np.zeros((2, 2), np.uint8)
    with pytest.raises(InputError, match=r"expected a mask of shape \(2, 2\)"):
        confusion_matrix(labels, labels, 2, mask=np.ones(shape, bool))


@pytest.mark.parametrize("names", [("a", "b"), ("a", "b", "c", "d")])
def test_a_confusion_matrix_of_another_class_count_is_an_error(names):
    with pytest.raises(InputError, match=f"square confusion matrix of {len(names)} classes"):
        scores_from_confusion(np.eye(3, dtype=np.int64), names)


def test_predictions_far_past_the_last_class_are_errors():
    labels = np.zeros((1, 2), np.uint8)
    with pytest.raises(InputError, match="got values up to 9"):
        confusion_matrix(labels, np.array([[0, 9]], np.uint8), 3)


def test_default_trimap_curve_is_the_documented_one():
    # docs/usage.md (`edgeseg eval`): bands of 2, 5, 10, 20, 40 and 80 px, 20 px the thesis's.
    assert DEFAULT_TRIMAP_WIDTHS_PX == (2, 5, 10, 20, 40, 80)
    scores = ConfusionAccumulator(NAMES).scores()
    assert list(scores["trimap"]) == ["2", "5", "10", "20", "40", "80"]


def test_negative_labels_and_predictions_are_errors():
    # int label maps can hold negatives; -1 is neither a class nor the ignore label 255.
    labels = np.array([[0, -1, 1]], np.int64)
    with pytest.raises(InputError, match=r"expected labels in 0…2 or 255, got \[-1\]"):
        confusion_matrix(labels, np.zeros((1, 3), np.int64), 3)
    with pytest.raises(InputError, match=r"expected predictions in 0…2"):
        confusion_matrix(np.zeros((1, 3), np.int64), np.array([[0, -1, 1]], np.int64), 3)


def test_bad_label_message_lists_the_first_ten_bad_values():
    labels = np.arange(6, 18, dtype=np.int64)[None]  # 12 distinct bad labels
    with pytest.raises(InputError, match=r"got \[6, 7, 8, 9, 10, 11, 12, 13, 14, 15\]$"):
        confusion_matrix(labels, np.zeros_like(labels), 6)


def test_labels_and_predictions_of_another_shape_either_way():
    for a, b in (((2, 3), (2, 2)), ((2, 2), (2, 3)), ((3, 2), (2, 2))):
        with pytest.raises(InputError, match="one shape"):
            confusion_matrix(np.zeros(a, np.uint8), np.zeros(b, np.uint8), 2)


@pytest.mark.parametrize("shape", [(3,), (3, 2), (2, 3), (3, 3, 3)])
def test_a_confusion_of_the_wrong_rank_or_not_square_is_an_error(shape):
    with pytest.raises(InputError, match="square confusion matrix of 3 classes"):
        scores_from_confusion(np.ones(shape, np.int64), ("a", "b", "c"))
    # As many rows as classes, one column too many: not square although the rows match.
    with pytest.raises(InputError, match="square confusion matrix of 2 classes"):
        scores_from_confusion(np.ones((2, 3), np.int64), ("a", "b"))


@pytest.mark.parametrize("shape", [(8,), (2, 8, 8)])
def test_trimap_band_needs_a_label_map(shape):
    with pytest.raises(InputError, match=r"expected a label map \(H, W\)"):
        trimap_band(np.zeros(shape, np.uint8), 10)


def test_trimap_band_across_descending_boundaries_and_its_narrowest_width():
    # Labels falling across the boundary (1 then 0) in both directions: the same bands.
    across = np.ones((30, 40), np.uint8)
    across[:, 20:] = 0
    down = np.ones((40, 30), np.uint8)
    down[20:, :] = 0
    assert np.flatnonzero(trimap_band(across, 10)[0]).tolist() == list(range(15, 25))
    assert np.flatnonzero(trimap_band(down, 10)[:, 0]).tolist() == list(range(15, 25))
    # A 1 px band is the two pixels beside the boundary line, each 0.5 px from it.
    assert np.flatnonzero(trimap_band(across, 1)[0]).tolist() == [19, 20]
    for bad in (0, -1, 0.0):
        with pytest.raises(InputError, match="positive band width"):
            trimap_band(across, bad)


@pytest.mark.parametrize("other", [dict(names=("a", "b"), ignore=255, widths=(1,)),
                                   dict(names=("a", "a"), ignore=255, widths=(2,)),
                                   dict(names=("a", "b"), ignore=0, widths=(2,))])
def test_merge_refuses_counts_of_other_classes_ignore_label_or_widths(other):
    # Each differs from ("a", "b"), 255, (2,) in one field, ordered below it, so a check
    # that only refused "greater" tuples would let it through.
    mine = ConfusionAccumulator(("a", "b"), 255, (2,))
    with pytest.raises(InputError, match="expected confusion counts"):
        mine.merge(ConfusionAccumulator(other["names"], other["ignore"], other["widths"]))
