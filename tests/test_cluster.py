import itertools

import numpy as np
import pytest

import hexframe as hf
from hexframe.cluster import cluster, kmeans_1d


def _brute_sse(x, k):
    x = np.sort(x)
    best = np.inf
    for cuts in itertools.combinations(range(1, x.size), k - 1):
        b = [0, *cuts, x.size]
        best = min(best, sum(((x[b[i]:b[i + 1]] - x[b[i]:b[i + 1]].mean()) ** 2).sum() for i in range(k)))
    return best


def test_kmeans_matches_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(150):
        m, k = int(rng.integers(1, 10)), int(rng.integers(1, 5))
        x = rng.normal(size=m).round(1)
        starts, sse = kmeans_1d(x, k)
        kk = min(k, np.unique(x).size)
        assert starts.size == kk
        np.testing.assert_allclose(sse, _brute_sse(x, kk), atol=1e-9)


def test_kmeans_targets_are_group_means_and_assignment_contiguous():
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(10, 0.1, 50), rng.normal(20, 0.1, 30), rng.normal(35, 0.2, 20)])
    c = cluster(x, 3, "kmeans")
    assert c.counts().tolist() == [50, 30, 20]
    for k in range(3):
        np.testing.assert_allclose(c.targets[k], x[c.assignment == k].mean(), atol=1e-12)
    order = np.argsort(x)
    assert np.all(np.diff(c.assignment[order]) >= 0)


def test_sort_equal_counts_as_the_seed():
    x = np.arange(1587, dtype=float)[::-1]  # 1587 springs -> 529 each for K = 3 (the seed's example)
    c = cluster(x, 3, "sort")
    assert c.counts().tolist() == [529, 529, 529]
    np.testing.assert_allclose(c.targets, [264.0, 793.0, 1322.0])
    assert cluster(np.arange(10.0), 3, "sort").counts().tolist() == [4, 3, 3]


def test_range_equal_width_bins():
    x = np.array([0.0, 1.0, 2.0, 9.0, 10.0])
    c = cluster(x, 2, "range")
    assert c.assignment.tolist() == [0, 0, 0, 1, 1]
    np.testing.assert_allclose(c.targets, [1.0, 9.5])
    np.testing.assert_allclose(c.edges, [0.0, 5.0, 10.0])
    c3 = cluster([0.0, 10.0], 3, "range")  # empty middle bin keeps its midpoint
    assert c3.counts().tolist() == [1, 0, 1]
    np.testing.assert_allclose(c3.targets[1], 5.0)


def _min_cover_brute(x, tol):
    """Smallest K such that K targets put every value within tol (contiguous groups of span <= 2 tol)."""
    x = np.sort(x)
    for k in range(1, x.size + 1):
        for cuts in itertools.combinations(range(1, x.size), k - 1):
            b = [0, *cuts, x.size]
            if all(x[b[i + 1] - 1] - x[b[i]] <= 2 * tol for i in range(k)):
                return k
    return x.size


def test_cover_is_minimal_and_within_tol():
    rng = np.random.default_rng(2)
    for _ in range(60):
        x = rng.uniform(0, 1, int(rng.integers(1, 9)))
        tol = float(rng.uniform(0.02, 0.3))
        c = cluster(x, None, "cover", tol=tol)
        assert c.k == _min_cover_brute(x, tol) == hf.metrics.variations(x, 2 * tol)
        assert np.all(np.abs(x - c.targets[c.assignment]) <= tol + 1e-12)


def test_thesis_lengths_cover():
    srf = hf.load_surface("thesis")
    x = hf.metrics.strut_lengths(hf.tessellate(srf, layout="thesis", num=50))
    c = cluster(x, None, "cover", tol=0.05)
    assert c.k == hf.metrics.variations(x, 0.1)
    assert np.abs(x - c.targets[c.assignment]).max() <= 0.05 + 1e-12


@pytest.mark.parametrize("kwargs", [dict(k=0), dict(k=-2), dict(k=1.5), dict(k=2, method="median"),
                                    dict(k=None, method="cover", tol=-0.1), dict(k=None, method="cover", tol=0)])
def test_bad_settings(kwargs):
    with pytest.raises(hf.SettingsError):
        cluster([1.0, 2.0, 3.0], **kwargs)


def test_empty_and_nonfinite():
    with pytest.raises(hf.SettingsError):
        cluster([], 2)
    with pytest.raises(hf.SettingsError):
        cluster([1.0, np.nan], 1)


def test_cover_count():
    from hexframe.cluster import cover_count

    lengths = np.array([1.0, 1.05, 1.3, 2.0, 2.19, 2.21])  # {1.0, 1.05}, {1.3}, {2.0, 2.19}, {2.21}: 2.0-2.21 > 0.2
    assert cover_count(lengths, 0.1) == hf.cluster(lengths, None, "cover", 0.1).k == 4
    assert cover_count(np.zeros(0), 0.1) == 0
