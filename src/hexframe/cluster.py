"""K target (stock) lengths for a set of strut lengths, and each strut's class.

Four rules, each splitting the *sorted* lengths into contiguous groups whose target is a representative value:

``sort`` (the seed's section 4.3 i)
    K groups of equal count of the sorted lengths (``numpy.array_split``: the first ``m % K`` groups take one
    more); target = mean of the group.
``range`` (the seed's section 4.3 ii)
    K equal-width bins of ``[min, max]`` (the maximum falls in the last bin); target = mean of the bin's members
    (an empty bin keeps its midpoint as target and has count 0).
``kmeans``
    Optimal 1D k-means: the partition of the sorted lengths into K contiguous groups with the least sum of
    squared deviations from the group means, by exact dynamic programming (as Ckmeans.1d.dp) with the
    divide-and-conquer speed-up (the optimal split is monotone), O(K m log m), vectorised level by level.
``cover``
    The certified minimum number of targets such that every length is within ``tol`` of its target: the greedy
    interval cover of the sorted lengths with groups spanning at most ``2 tol``, target = the group's midpoint.
    So ``|L - target| <= tol`` for every strut, and no ``K - 1`` targets can achieve that (any set of targets
    with every length within ``tol`` of one of them is a cover by intervals of width ``2 tol``, and the greedy
    cover is minimum). K equals ``metrics.variations(lengths, 2 tol)``.

Every rule also returns the class *edges*: the smallest member of each class (the lower end of its range;
for ``range`` the bin's left edge), which the seed's release uses to pick a spring's class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import positive_int, positive_number
from .errors import SettingsError
from .metrics import variation_groups

__all__ = ["Clustering", "cluster", "cover_count", "kmeans_1d", "CLUSTER_METHODS"]

CLUSTER_METHODS = ("sort", "range", "kmeans", "cover")


@dataclass(frozen=True, eq=False)
class Clustering:
    """Targets and assignment of a set of lengths.

    targets : (K,) float, ascending, surface units
    assignment : (m,) int64, class index of each length
    edges : (K + 1,) float, lower end of each class's range, then the largest length
    method : str, the rule that made them
    """

    targets: np.ndarray
    assignment: np.ndarray
    edges: np.ndarray
    method: str

    def __post_init__(self) -> None:
        for name in ("targets", "assignment", "edges"):
            a = np.array(getattr(self, name), copy=True)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def k(self) -> int:
        """Number of targets."""
        return int(self.targets.size)

    def counts(self) -> np.ndarray:
        """(K,) int64 members per class."""
        return np.bincount(self.assignment, minlength=self.k).astype(np.int64)


def _sse_table(s1: np.ndarray, s2: np.ndarray, j: np.ndarray, i: np.ndarray) -> np.ndarray:
    """Sum of squared deviations of sorted values j..i (inclusive) from their mean, via prefix sums."""
    cnt = (i - j + 1).astype(np.float64)
    a = s1[i + 1] - s1[j]
    return np.maximum((s2[i + 1] - s2[j]) - a * a / cnt, 0.0)


def kmeans_1d(values: np.ndarray, k: int) -> tuple[np.ndarray, float]:
    """Optimal 1D k-means of ``values`` by exact dynamic programming.

    ``D[c][i]`` is the least within-group sum of squares of the first ``i + 1`` sorted values in ``c + 1``
    groups; ``D[c][i] = min_j D[c-1][j-1] + sse(j, i)``. The optimal ``j`` is non-decreasing in ``i``, so each
    row is computed by divide and conquer; all subproblems of one recursion level are evaluated together.

    Parameters
    ----------
    values : (m,) float
    k : int, number of groups (at most the number of distinct values is used)

    Returns
    -------
    starts : (K,) int64, index into the sorted values where each group begins (starts[0] == 0)
    sse : float, the optimal within-group sum of squares
    """
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    m = x.size
    if m == 0:
        return np.zeros(0, dtype=np.int64), 0.0
    k = int(min(k, np.unique(x).size))
    xc = x - x.mean()
    s1 = np.concatenate([[0.0], np.cumsum(xc)])
    s2 = np.concatenate([[0.0], np.cumsum(xc * xc)])
    idx = np.arange(m)
    prev = _sse_table(s1, s2, np.zeros(m, dtype=np.int64), idx)
    back = np.zeros((k, m), dtype=np.int64)
    for c in range(1, k):
        cur = np.full(m, np.inf)
        arg = np.zeros(m, dtype=np.int64)
        # intervals of i (ilo..ihi) with candidate j range (jlo..jhi); group c needs j >= c
        ilo, ihi = np.array([c]), np.array([m - 1])
        jlo, jhi = np.array([c]), np.array([m - 1])
        while ilo.size:
            mid = (ilo + ihi) // 2
            top = np.minimum(mid, jhi)
            cnt = top - jlo + 1
            seg = np.repeat(np.arange(mid.size), cnt)
            offs = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            j = jlo[seg] + offs
            i = mid[seg]
            val = prev[j - 1] + _sse_table(s1, s2, j, i)
            # first argmin per segment
            start = np.cumsum(cnt) - cnt
            best = np.minimum.reduceat(val, start)
            hit = np.flatnonzero(val <= best[seg])
            first = hit[np.searchsorted(seg[hit], np.arange(mid.size))]
            opt = j[first]
            cur[mid], arg[mid] = best, opt
            left = mid - 1 >= ilo
            right = mid + 1 <= ihi
            ilo, ihi, jlo, jhi = (
                np.concatenate([ilo[left], mid[right] + 1]),
                np.concatenate([mid[left] - 1, ihi[right]]),
                np.concatenate([jlo[left], opt[right]]),
                np.concatenate([opt[left], jhi[right]]),
            )
        back[c] = arg
        prev = cur
    starts = np.zeros(k, dtype=np.int64)
    end = m - 1
    for c in range(k - 1, 0, -1):
        starts[c] = back[c, end]
        end = starts[c] - 1
    return starts, float(prev[m - 1])


def _check_k(k, m: int) -> int:
    kk = positive_int(k, "lengths", what="a positive whole number of targets")
    if m == 0:
        raise SettingsError("lengths: there are no struts to cluster")
    return kk


def _from_groups(x: np.ndarray, order: np.ndarray, starts: np.ndarray, method: str, mid: bool) -> Clustering:
    """Targets (means, or midpoints with ``mid``) and assignment from group starts in the sorted order."""
    m = x.size
    s = x[order]
    label_sorted = np.zeros(m, dtype=np.int64)
    label_sorted[starts[1:]] = 1
    label_sorted = np.cumsum(label_sorted)
    ends = np.append(starts[1:], m) - 1
    if mid:
        targets = 0.5 * (s[starts] + s[ends])
    else:
        targets = np.add.reduceat(s, starts) / (ends - starts + 1)
    assignment = np.empty(m, dtype=np.int64)
    assignment[order] = label_sorted
    edges = np.append(s[starts], s[-1])
    return Clustering(targets, assignment, edges, method)


def cluster(lengths: np.ndarray, k: int | None = None, method: str = "kmeans", tol: float | None = None) -> Clustering:
    """Split strut lengths into K classes and give each a target length.

    Parameters
    ----------
    lengths : (m,) float, surface units
    k : int
        Number of targets (``sort``, ``range``, ``kmeans``); ignored by ``cover``, which finds the minimum.
    method : {"sort", "range", "kmeans", "cover"}
    tol : float
        ``cover`` only: every length ends within ``tol`` of its target.

    Returns
    -------
    Clustering
        ``targets`` (K,) ascending, ``assignment`` (m,), ``edges`` (K + 1,).

    Raises
    ------
    SettingsError
        Unknown method, K not a positive whole number, no lengths, non-finite lengths, bad ``tol``.

    Examples
    --------
    >>> c = cluster([1.0, 1.1, 5.0, 5.2], 2, "kmeans")
    >>> c.targets.tolist(), c.assignment.tolist()
    ([1.05, 5.1], [0, 0, 1, 1])
    """
    x = np.asarray(lengths, dtype=np.float64).ravel()
    if method not in CLUSTER_METHODS:
        raise SettingsError(f"cluster: unknown method {method!r}; choose one of {', '.join(CLUSTER_METHODS)}")
    if not np.all(np.isfinite(x)):
        raise SettingsError("lengths: strut lengths must be finite")
    order = np.argsort(x, kind="stable")
    m = x.size
    if method == "cover":
        t = positive_number(tol, "tol")
        if m == 0:
            raise SettingsError("lengths: there are no struts to cluster")
        starts = variation_groups(x, 2.0 * t)
        return _from_groups(x, order, starts, method, mid=True)
    kk = _check_k(k, m)
    s = x[order]
    if method == "sort":
        kk = min(kk, m)
        sizes = np.full(kk, m // kk)
        sizes[: m % kk] += 1
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        return _from_groups(x, order, starts, method, mid=False)
    if method == "kmeans":
        starts, _ = kmeans_1d(x, kk)
        return _from_groups(x, order, starts, method, mid=False)
    # range: equal-width bins of [min, max]
    lo, hi = float(s[0]), float(s[-1])
    width = (hi - lo) / kk
    if width > 0:
        label = np.minimum(((x - lo) / width).astype(np.int64), kk - 1)
    else:
        label = np.zeros(m, dtype=np.int64)
    left = lo + width * np.arange(kk)
    counts = np.bincount(label, minlength=kk)
    sums = np.bincount(label, weights=x, minlength=kk)
    targets = np.where(counts > 0, sums / np.maximum(counts, 1), left + 0.5 * width)
    edges = np.append(left, hi)
    return Clustering(targets, label, edges, method)


def cover_count(lengths: np.ndarray, tol: float) -> int:
    """The fewest targets that put every length within ``tol`` of one (``cover``'s K; 0 for no lengths)."""
    lengths = np.asarray(lengths, dtype=np.float64)
    return cluster(lengths, None, "cover", tol).k if lengths.size else 0
