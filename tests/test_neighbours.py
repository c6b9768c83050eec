"""Pair list from the cell list against brute force in a periodic cell; history transfer."""

import numpy as np
import pytest

from suspsim._kernels.neighbours import build_pairs, carry_history
from suspsim._kernels.packing import random_sequential_addition


def brute_force(x, radius, group, length, width, margin):
    pairs = set()
    n = len(radius)
    for i in range(n):
        for j in range(i + 1, n):
            if group[i] != 0 and group[i] == group[j]:
                continue
            d = x[j] - x[i]
            d[0] -= length * np.round(d[0] / length)
            d[2] -= width * np.round(d[2] / width)
            if np.dot(d, d) < (radius[i] + radius[j] + margin) ** 2:
                pairs.add((i, j))
    return pairs


@pytest.mark.parametrize("length,width,seed", [(0.5, 0.4, 0), (0.2, 0.2, 1), (0.13, 0.3, 2)])
def test_pairs_match_brute_force(length, width, seed):
    # box sizes give 1, 2 and several cells per periodic axis
    rng = np.random.default_rng(seed)
    n = 300
    radius = rng.uniform(0.01, 0.02, n)
    height = 0.3
    x = np.column_stack([rng.uniform(0, length, n), rng.uniform(0, height, n),
                         rng.uniform(0, width, n)])
    group = rng.choice(np.array([0, 0, 1, 2], np.int8), n)
    margin = 0.006
    pi, pj = build_pairs(x, radius, group, length, width, margin)
    got = list(zip(pi.tolist(), pj.tolist()))
    assert len(got) == len(set(got)), "a pair appears twice"
    assert set(got) == brute_force(x, radius, group, length, width, margin)
    keys = pi * n + pj
    assert np.all(np.diff(keys) > 0), "pairs must be sorted by (i, j)"


def test_history_follows_pairs():
    old_i = np.array([0, 0, 2, 5])
    old_j = np.array([1, 3, 4, 6])
    hist = np.arange(12, dtype=float).reshape(4, 3)
    new_i = np.array([0, 1, 2, 5])
    new_j = np.array([3, 2, 4, 6])
    new = carry_history(old_i, old_j, hist, new_i, new_j, 10)
    np.testing.assert_array_equal(new, [hist[1], [0, 0, 0], hist[2], hist[3]])


def test_random_sequential_addition_has_no_overlap():
    rng = np.random.default_rng(3)
    radius = np.sort(rng.uniform(0.015, 0.035, 400))[::-1].copy()
    length = width = 0.4
    height = 4 / 3 * np.pi * np.sum(radius**3) / (length * width * 0.3)
    x, placed = random_sequential_addition(radius, length, height, width, 7, 10_000)
    assert placed == len(radius)
    pi, pj = build_pairs(x, radius, np.zeros(len(radius), np.int8), length, width, 0.0)
    assert len(pi) == 0  # no pair closer than touching
    assert np.all(x[:, 1] >= radius) and np.all(x[:, 1] <= height - radius)
