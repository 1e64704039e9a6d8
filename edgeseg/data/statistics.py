"""Class pixel statistics: counts, frequencies and the thesis-style table (thesis table 4.2)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from edgeseg.errors import InputError, describe_array


def class_pixel_counts(labels: np.ndarray, num_classes: int, ignore_index: int = 255) -> np.ndarray:
    """Pixels per class, int64 (num_classes,); ``ignore_index`` pixels are not counted.

    labels: integer array of any shape. Values that are neither a class nor ignore are an
    ``InputError`` (they would silently corrupt a frequency table or a loss).
    """
    flat = np.asarray(labels).reshape(-1)
    if not np.issubdtype(flat.dtype, np.integer):
        raise InputError(f"labels: expected an integer array, got {describe_array(labels)}")
    counts = np.bincount(flat.astype(np.int64, copy=False), minlength=max(num_classes, 256))
    bad = [int(v) for v in np.flatnonzero(counts) if v >= num_classes and v != ignore_index]
    if bad:
        raise InputError(f"labels: expected values in 0..{num_classes - 1} or {ignore_index}, got "
                         f"{bad[:10]}")
    return counts[:num_classes].astype(np.int64)


def class_frequencies(counts: np.ndarray) -> np.ndarray:
    """Fractions of labelled pixels per class, float64 (C,); zeros when nothing is labelled."""
    counts = np.asarray(counts, np.float64)
    total = counts.sum()
    return counts / total if total > 0 else np.zeros_like(counts)


def frequency_table(class_names: Sequence[str], counts_by_split: Mapping[str, np.ndarray]) -> str:
    """Markdown table of class frequencies in percent, one column per split (thesis table 4.2)."""
    splits = list(counts_by_split)
    freqs = {s: class_frequencies(counts_by_split[s]) * 100 for s in splits}
    lines = ["| class | " + " | ".join(splits) + " |", "|---|" + "---:|" * len(splits)]
    for i, name in enumerate(class_names):
        lines.append(f"| {name} | " + " | ".join(f"{freqs[s][i]:.1f}" for s in splits) + " |")
    totals = " | ".join(f"{int(np.sum(counts_by_split[s])):,}" for s in splits)
    lines.append(f"| *pixels* | {totals} |")
    return "\n".join(lines) + "\n"
