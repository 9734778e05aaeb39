"""The sparse least-squares engine that relaxation and rationalisation share.

A bounded Levenberg-Marquardt method for ``min_x 1/2 |r(x)|^2`` with ``lower <= x <= upper``, where the caller
supplies the residual vector and its sparse Jacobian (analytic, assembled from residual blocks). Each step solves
the damped normal equations ``(J^T J + lam D) dx = -J^T r`` (D: Marquardt scaling, the diagonal of J^T J) with a
sparse direct factorisation; variables resting on a bound with the gradient pointing outward are held (active
set), and steps are projected onto the box. Damping follows Nielsen's gain-ratio rule.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cvxopt
import numpy as np
import pymetis
import qdldl
import scipy.sparse as sp
from cvxopt import cholmod
from scipy.sparse.linalg import cg, splu

from . import pardiso

__all__ = ["LMSettings", "LMResult", "LDL", "Cholesky", "factorize", "levenberg_marquardt", "check_jacobian",
           "stack_blocks", "DIRECT_SOLVERS", "GramMatrix", "ReusedFactorization", "ShiftedMatrix",
           "nested_dissection", "resolve_solver"]

DIRECT_SOLVERS = ("auto", "cholesky", "ldl", "cholmod", "pardiso", "lu")
CHOLMOD_FROM = 10_000  # unknowns: "auto" uses a supernodal Cholesky from here on, qdldl's LDL^T below
# unknowns from which "cholesky" (and "auto") takes MKL's PARDISO instead of CHOLMOD where MKL is installed, for
# a steady pattern (analysed once: the interior point). The relaxation's interior-point matrix: a numerical
# factorisation took 27 ms against 91 ms at 19,461 unknowns, 0.55-0.58 s against 2.3 s at 198,469, and
# 2.0-2.5 ms against 4.2-4.8 ms at 2,117 (its solve 1.0 ms against 0.4 there)
PARDISO_FROM = 10_000
# the same for factorisations analysed anew each time (the LM's, whose pattern follows the active terms): PARDISO's
# analysis costs about three numerical factorisations. Rationalising hex 50 x 97 (30,000 unknowns, 70 analyses
# in 70 steps) took 18.5 s with it against 17.0 s with CHOLMOD; hex 158 x 316 (301,467 unknowns) 112.6 against 182.7
PARDISO_FRESH_FROM = 100_000
# unknowns from which ReusedFactorization(steady=True) offers CHOLMOD a nested-dissection ordering; the
# relaxation's interior-point matrix: numeric factorisation 0.125 -> 0.09 s at 19,461 unknowns (the dissection
# 0.16 s, once), 4.2 -> 2.5 s at 198,469 (2.3 s once), no gain at 1,893
METIS_FROM = 10_000
# GramMatrix.values from this many pairs on: the pairs are summed in GRAM_PARTS fixed parts on as many threads
# (numpy's gathers and bincount release the GIL), GRAM_BLOCK pairs per gather. The parts are fixed, not the core
# count, so the sums are the same bits on every machine; below the threshold one sum in pair order, as before
GRAM_SPLIT_FROM = 2**22
GRAM_PARTS = 2
GRAM_BLOCK = 2**22

log = logging.getLogger("hexframe")

ResidualFn = Callable[[np.ndarray], tuple[np.ndarray, sp.spmatrix]]


@dataclass(frozen=True)
class LMSettings:
    """Stopping rules and damping of :func:`levenberg_marquardt`.

    max_iter : iterations at most
    ftol : stop when the relative cost decrease of an accepted step is below this
    xtol : stop when the step's largest component is below this (in the variables' units)
    gtol : stop when the largest projected gradient component is below this
    cost_target : stop as soon as the cost is at or below this (e.g. every residual within its tolerance)
    lam0 : initial damping relative to the largest diagonal entry of J^T J
    dense_tail : the last ``dense_tail`` variables couple to many residuals (e.g. shared target lengths); they
        are eliminated by a Schur complement so that the sparse factorisation sees only the sparse block
    solver : "ldl" (sparse LDL^T of the symmetric positive definite damped normal matrix, qdldl with AMD
        ordering: exact, and 4.8x faster than "lu" on the thesis relaxation, 3.4 ms vs 16 ms per factorisation),
        "cholmod" (supernodal sparse Cholesky, exact: the fastest from ~1e4 unknowns on), "pardiso" (MKL's
        supernodal sparse Cholesky, where MKL is installed: 3-4x faster than CHOLMOD at 1e4-1e5 nodes),
        "cholesky" (PARDISO from ``PARDISO_FRESH_FROM`` unknowns on where MKL is installed, CHOLMOD otherwise), "auto"
        (the default: "cholesky" from ``CHOLMOD_FROM`` free unknowns on, "ldl" below), "lu" (scipy's SuperLU,
        exact) or "cg" (Jacobi-preconditioned conjugate gradients, inexact; ignores ``dense_tail``)
    permc_spec : column ordering of the "lu" solver (scipy.sparse.linalg.splu); COLAMD was measured 45x faster
        than MMD_AT_PLUS_A on the thesis case's normal matrix (0.031 s vs 1.41 s per factorisation)
    cg_rtol, cg_maxiter : relative residual and iteration cap of the "cg" solver
    """

    max_iter: int = 100
    ftol: float = 1e-12
    xtol: float = 1e-12
    gtol: float = 1e-12
    cost_target: float = 0.0
    lam0: float = 1e-4
    dense_tail: int = 0
    solver: str = "auto"
    permc_spec: str = "COLAMD"
    cg_rtol: float = 1e-3
    cg_maxiter: int = 500


@dataclass(frozen=True)
class LMResult:
    """x (n,), cost 1/2 |r|^2, residuals (k,), iterations, converged, reason, cost history, wall time (s)."""

    x: np.ndarray
    cost: float
    residuals: np.ndarray
    iterations: int
    converged: bool
    reason: str
    history: list[float] = field(default_factory=list)
    seconds: float = 0.0


def stack_blocks(blocks: list[tuple[np.ndarray, sp.spmatrix]]) -> tuple[np.ndarray, sp.csr_matrix]:
    """Concatenate residual blocks (r_i (k_i,), J_i (k_i, n)) into one residual vector and Jacobian."""
    r = np.concatenate([b[0] for b in blocks])
    jac = sp.vstack([b[1] for b in blocks], format="csr")
    return r, jac


def check_jacobian(fun: ResidualFn, x: np.ndarray, h: float = 1e-6, columns: np.ndarray | None = None) -> float:
    """Largest |J_analytic - J_central_difference| over ``columns`` (default all); for tests."""
    _, jac = fun(x)
    jac = sp.csc_matrix(jac)
    cols = np.arange(x.size) if columns is None else np.asarray(columns)
    worst = 0.0
    for c in cols:
        e = np.zeros_like(x)
        e[c] = h
        fd = (fun(x + e)[0] - fun(x - e)[0]) / (2 * h)
        worst = max(worst, float(np.max(np.abs(fd - jac[:, c].toarray().ravel()), initial=0.0)))
    return worst


def _upper(a: sp.spmatrix) -> sp.csc_matrix:
    """The upper triangle (diagonal included) of a square sparse matrix, CSC with sorted indices (a cheaper
    scipy.sparse.triu: no COO round trip)."""
    a = sp.csc_matrix(a)
    a.sort_indices()
    col = np.repeat(np.arange(a.shape[1]), np.diff(a.indptr))
    keep = a.indices <= col
    ptr = np.concatenate([[0], np.cumsum(np.bincount(col[keep], minlength=a.shape[1]))])
    return sp.csc_matrix((a.data[keep], a.indices[keep], ptr), shape=a.shape)


def _same_pattern(u: sp.csc_matrix, pattern: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether the CSC matrix ``u`` has the stored (indptr, indices) pattern (a factorisation can be updated)."""
    return np.array_equal(u.indptr, pattern[0]) and np.array_equal(u.indices, pattern[1])


class LDL:
    """Sparse LDL^T factorisation of a symmetric positive definite (n, n) matrix (qdldl, AMD ordering);
    ``solve(b)`` takes b (n,) or (n, k). ``update(u)`` re-uses the ordering and symbolic analysis for an upper
    triangle ``u`` of the same :attr:`pattern` (qdldl's ``update``, 0.4x the cost of a fresh factorisation on the
    thesis case; :class:`ReusedFactorization` decides). ``a`` may be the full matrix or, with ``upper=True``, its
    upper triangle as from :func:`_upper`."""

    def __init__(self, a: sp.spmatrix, upper: bool = False):
        u = a if upper else _upper(a)
        self.pattern = (u.indptr, u.indices)  # (indptr, indices) of the upper triangle factorised
        self._solver = qdldl.Solver(u, upper=True)

    def update(self, u: sp.csc_matrix) -> LDL:
        """This factorisation, re-done for the upper triangle ``u`` of :attr:`pattern` (other values)."""
        self._solver.update(u, upper=True)
        return self

    def solve(self, b: np.ndarray) -> np.ndarray:
        if b.ndim == 1:
            return self._solver.solve(b)
        return np.column_stack([self._solver.solve(np.ascontiguousarray(b[:, j])) for j in range(b.shape[1])])


def nested_dissection(u: sp.csc_matrix, dense: float = 10.0) -> np.ndarray:
    """A fill-reducing ordering of the symmetric matrix whose upper triangle (or full pattern) is ``u`` (n, n):
    METIS's multilevel nested dissection (pymetis) of its graph, with the dense rows (more than ``dense``
    times the median number of neighbours, such as a variable every residual shares) left out of the graph
    and ordered last. Returns (n,) int64, ``p[k]`` the row that comes k-th (CHOLMOD's ``p``)."""
    pat = sp.csc_matrix((np.ones(u.nnz, dtype=np.int8), u.indices, u.indptr), shape=u.shape).tocsr()
    pat = (pat + pat.T).tocsr()  # the symmetric pattern
    pat.setdiag(0)
    pat.eliminate_zeros()
    degree = np.diff(pat.indptr)
    hub = degree > dense * max(float(np.median(degree)), 1.0)
    keep = np.flatnonzero(~hub)
    graph = pat[keep][:, keep].tocsr() if hub.any() else pat
    perm, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(graph.indptr.astype(np.int64),
                                                             graph.indices.astype(np.int64)))
    return np.concatenate([keep[np.asarray(perm, dtype=np.int64)], np.flatnonzero(hub)])


class Cholesky:
    """Sparse Cholesky factorisation of a symmetric positive definite (n, n) matrix: CHOLMOD (supernodal)
    through cvxopt; the same interface as :class:`LDL`. The fill-reducing ordering is CHOLMOD's own (AMD); an
    ``ordering`` (n,) int, ``ordering[k]`` the row that comes k-th (e.g. :func:`nested_dissection`), is offered
    beside it, and CHOLMOD's analysis keeps whichever gives the sparser factor (its default strategy: on the
    relaxation's interior-point matrix it kept AMD at 381 unknowns, the same iterates bit for bit, and the
    dissection at 198,469, where the factorisation took 2.5 s instead of 4.2). Measured
    on the rationalisation's normal matrix: on par with :class:`LDL` at 3e3 unknowns, 2.4x faster at 3e4 and
    3.4-4.5x at 3e5 (1.7 s against 7.8 s per factorisation in one run, 2.4 s against 8.3 s in ``make bench``),
    where the supernodes pay off."""

    def __init__(self, a: sp.spmatrix, upper: bool = False, ordering: np.ndarray | None = None):
        u = a if upper else _upper(a)
        self.pattern = (u.indptr.copy(), u.indices.copy())  # (indptr, indices) of the upper triangle factorised
        self._matrix, self._order = self._lower(u)
        if ordering is None:
            self._factor = cholmod.symbolic(self._matrix, uplo="L")
        else:
            p = cvxopt.matrix(np.asarray(ordering, dtype=np.int64).tolist(), tc="i")
            self._factor = cholmod.symbolic(self._matrix, p=p, uplo="L")
        cholmod.numeric(self._matrix, self._factor)

    @staticmethod
    def _lower(u: sp.csc_matrix):
        """The lower triangle as a cvxopt matrix, and the order (nnz,) of ``u.data`` in its values: a
        refactorisation with the same pattern only re-orders the values (0.2 ms against 14 ms for building
        the matrix anew at 1e5 entries: cvxopt sorts the triplets, in time quadratic in a column's length)."""
        low = sp.csc_matrix((np.arange(u.nnz), u.indices, u.indptr), shape=u.shape).T.tocsc()
        low.sort_indices()
        order = low.data.astype(np.int64)
        col = np.repeat(np.arange(low.shape[1], dtype=np.int64), np.diff(low.indptr))
        values = cvxopt.matrix(np.ascontiguousarray(u.data[order], dtype=np.float64))
        return cvxopt.spmatrix(values, cvxopt.matrix(low.indices.astype(np.int64)), cvxopt.matrix(col),
                               low.shape), order

    def update(self, u: sp.csc_matrix) -> Cholesky:
        """This factorisation, re-done for the upper triangle ``u`` of :attr:`pattern` (other values): the
        analysis and the ordering are kept."""
        self._matrix.V = cvxopt.matrix(np.ascontiguousarray(u.data[self._order], dtype=np.float64))
        cholmod.numeric(self._matrix, self._factor)
        return self

    def solve(self, b: np.ndarray) -> np.ndarray:
        x = cvxopt.matrix(np.array(b, dtype=np.float64, order="F", ndmin=2).reshape(b.shape[0], -1))
        cholmod.solve(self._factor, x)
        out = np.array(x)
        return out.ravel() if b.ndim == 1 else out


def resolve_solver(solver: str, n: int, steady: bool = False) -> str:
    """The direct solver "auto" and "cholesky" stand for at ``n`` unknowns (others stand for themselves), for a
    pattern analysed once (``steady``) or anew each time."""
    if solver == "auto":
        solver = "cholesky" if n >= CHOLMOD_FROM else "ldl"
    if solver == "cholesky":
        solver = "pardiso" if n >= (PARDISO_FROM if steady else PARDISO_FRESH_FROM) and pardiso.available() \
            else "cholmod"
    if solver == "pardiso" and not pardiso.available():
        raise RuntimeError("solver 'pardiso': MKL's runtime library is not installed (pip install mkl)")
    return solver


def factorize(a: sp.spmatrix, solver: str = "auto"):
    """A direct factorisation of the symmetric positive definite ``a`` (full matrix) with ``solve(b)``:
    ``"ldl"`` (:class:`LDL`), ``"cholmod"`` (:class:`Cholesky`), ``"pardiso"``
    (:class:`hexframe.pardiso.Pardiso`), ``"lu"`` (SuperLU), ``"cholesky"`` (PARDISO from ``PARDISO_FRESH_FROM``
    unknowns on where MKL is installed, CHOLMOD otherwise) or ``"auto"``: "cholesky" from ``CHOLMOD_FROM``
    unknowns on, LDL^T below it (faster there: no supernodes to gain, less overhead)."""
    if solver not in DIRECT_SOLVERS:
        raise ValueError(f"solver: expected one of {DIRECT_SOLVERS}, got {solver!r}")
    solver = resolve_solver(solver, a.shape[0])
    if solver == "lu":
        return splu(sp.csc_matrix(a), permc_spec="COLAMD")
    if solver == "pardiso":
        return pardiso.Pardiso(a)
    return LDL(a) if solver == "ldl" else Cholesky(a)


class GramMatrix:
    """The upper triangle of ``sum_b M_b^T diag(w_b) M_b`` (CSC, every diagonal entry stored) for sparse blocks
    M_b (k_b, n) whose patterns stay fixed, assembled with no sparse product: the pairs of entries that share a
    row, and where their product lands, are found once; each assembly is one product per pair (rows of equal
    length gathered whole, the pairs taken along them) and a bincount, in GRAM_PARTS parts on threads from
    GRAM_SPLIT_FROM pairs on. The interior point's matrix (J^T J + A^T Sigma A) on the thesis case (1.5e5 pairs):
    2.8-3.2 ms against 4.9-5.7 ms with scipy's products, triangle extraction and diagonal shift. The
    rationalisation's interior-point pass at 1e5 nodes (hex 223 x 223, slide): 0.39 s a call against 1.36 s
    in one pair-order sum over gathered pair indices (cProfile of the whole run, 30 calls: 11.7 s against
    40.7 s). Memory: one index array of the pair count (int32 above 2**22 pairs) and the pattern; below
    GRAM_SPLIT_FROM pairs also the two entries of each pair (two intp arrays), so that an assembly is two gathers,
    a product and a bincount (the thesis case: 0.95 ms against 1.44 ms a call, the same bits)."""

    def __init__(self, blocks: list[sp.spmatrix]):
        blocks = self.canonical(blocks)
        self.n = n = blocks[0].shape[1]
        self._patterns = [(b.indptr.copy(), b.indices.copy()) for b in blocks]
        self._rows = [np.repeat(np.arange(b.shape[0]), np.diff(b.indptr)) for b in blocks]
        # the pattern: every diagonal entry and the upper triangle of |M|^T |M| (scipy, in C: lean on memory)
        ones = sp.vstack([sp.csr_matrix((np.ones(b.nnz), b.indices, b.indptr), shape=b.shape) for b in blocks])
        upper = _upper((ones.T @ ones + sp.identity(n, format="csc")).tocsc())
        self.rows, self.indptr = upper.indices.astype(np.int64), upper.indptr.astype(np.int64)
        self.cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.indptr))
        self._keys = self.cols * n + self.rows  # ascending: CSC order with sorted rows
        self.diagonal_positions = np.searchsorted(self._keys, np.arange(n, dtype=np.int64) * (n + 1))
        # the pairs: per run of equally long rows, the rows' first entries and the pairs (i <= j) within a row;
        # where each product lands, in the order values() makes them (row by row, pairs in triu order)
        sizes = [b.nnz for b in blocks]
        pairs = sum(int(np.sum(np.diff(b.indptr) * (np.diff(b.indptr) + 1) // 2)) for b in blocks)
        index = np.intp if pairs <= 2**22 else np.int32  # intp scatters faster; int32 halves the memory
        cols = np.concatenate([b.indices for b in blocks]).astype(np.int64)
        self._target = np.empty(pairs, dtype=index)
        # below GRAM_SPLIT_FROM pairs, each pair's two entries in the blocks' stacked data, for one gather each
        flat = ([], []) if pairs < GRAM_SPLIT_FROM else None
        self._runs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []  # (starts, entries, i, j)
        self._batch_list: list[tuple[int, int, int, int]] = []  # (run, first row, end row, first pair)
        at = 0
        for b, offset in zip(blocks, np.concatenate([[0], np.cumsum(sizes)[:-1]]), strict=True):
            length = np.diff(b.indptr)
            for size in np.unique(length[length > 0]):
                i, j = np.triu_indices(int(size))
                rows = b.indptr[:-1][length == size] + offset
                self._runs.append((rows, np.arange(int(size)), i, j))
                for lo, hi in self._batches(rows.size, i.size):
                    self._batch_list.append((len(self._runs) - 1, lo, hi, at))
                    starts = rows[lo:hi]
                    e1, e2 = (starts[:, None] + i).ravel(), (starts[:, None] + j).ravel()
                    c1, c2 = np.minimum(cols[e1], cols[e2]), np.maximum(cols[e1], cols[e2])
                    end = at + e1.size
                    self._target[at:end] = np.searchsorted(self._keys, c2 * n + c1)
                    at = end
                    if flat is not None:
                        flat[0].append(e1)
                        flat[1].append(e2)
        self._flat = None if flat is None else tuple(
            np.concatenate(f) if f else np.zeros(0, dtype=np.intp) for f in flat)

    @staticmethod
    def _batches(rows: int, per_row: int) -> list[tuple[int, int]]:
        """Row ranges [lo, hi) of at most GRAM_BLOCK pairs (``per_row`` each; at least one row)."""
        step = max(1, GRAM_BLOCK // per_row)
        return [(lo, min(lo + step, rows)) for lo in range(0, rows, step)]

    def _products(self, data: np.ndarray, run: int, lo: int, hi: int) -> np.ndarray:
        """The pair products of rows [lo, hi) of run ``run``, row by row (as ``_target`` lists them)."""
        starts, entries, i, j = self._runs[run]
        rows = data[starts[lo:hi, None] + entries]  # (rows, size): each row's entries
        return (np.take(rows, i, axis=1) * np.take(rows, j, axis=1)).ravel()

    @staticmethod
    def canonical(blocks: list[sp.spmatrix]) -> list[sp.csr_matrix]:
        """The blocks as CSR with sorted indices and no duplicates (copies only where needed), the form
        :meth:`matches` and :meth:`values` read."""
        out = []
        for b in blocks:
            if sp.isspmatrix_csr(b) and b.has_canonical_format:  # as it is (a new object would re-check it)
                out.append(b)
                continue
            b = sp.csr_matrix(b)
            if not b.has_canonical_format:
                b = b.copy()
                b.sum_duplicates()
            out.append(b)
        return out

    def matches(self, blocks: list[sp.spmatrix]) -> bool:
        """Whether ``blocks`` have the patterns this was built for (so that :meth:`values` applies)."""
        return len(blocks) == len(self._patterns) and all(
            sp.isspmatrix_csr(b) and b.has_canonical_format and np.array_equal(b.indptr, p[0])
            and np.array_equal(b.indices, p[1]) for b, p in zip(blocks, self._patterns, strict=True))

    def values(self, blocks: list[sp.spmatrix], weights: list[np.ndarray | None]) -> np.ndarray:
        """The stored entries (nnz,) of the upper triangle for these blocks (canonical, same patterns: see
        :meth:`matches`) and row weights w_b (k_b,) >= 0 (None: ones)."""
        scaled = [b.data if w is None else b.data * np.sqrt(w)[rows]
                  for b, w, rows in zip(blocks, weights, self._rows, strict=True)]
        data = np.concatenate(scaled)
        size = self._keys.size
        if self._flat is not None:  # the products in the order _target lists them, as _products makes them
            products = data[self._flat[0]]
            products *= data[self._flat[1]]
            return np.bincount(self._target, products, minlength=size)

        def part(batches):  # the sum over a run of batches, one bincount per batch (bounded temporaries)
            out = np.zeros(size)
            for run, lo, hi, first in batches:
                prod = self._products(data, run, lo, hi)
                out += np.bincount(self._target[first:first + prod.size], prod, minlength=size)
            return out

        with ThreadPoolExecutor(GRAM_PARTS) as pool:
            total, *rest = pool.map(part, self._parts())
        for other in rest:
            total += other
        return total

    def _parts(self) -> list[list[tuple[int, int, int, int]]]:
        """The batches in GRAM_PARTS consecutive runs of about equal pair counts (fixed by the pattern alone)."""
        firsts = np.array([b[3] for b in self._batch_list] + [self._target.size])
        cuts = np.searchsorted(firsts, np.linspace(0, self._target.size, GRAM_PARTS + 1)[1:-1])
        edges = [0, *cuts.tolist(), len(self._batch_list)]
        return [self._batch_list[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True)]

    def diagonals(self, blocks: list[sp.spmatrix], weights: list[np.ndarray | None]) -> list[np.ndarray]:
        """Each block's own part of the diagonal, diag(M_b^T diag(w_b) M_b) (n,) per block (same arguments as
        :meth:`values`, or their first few blocks)."""
        return [np.bincount(b.indices, b.data ** 2 if w is None else b.data ** 2 * w[rows], minlength=self.n)
                for b, w, rows in zip(blocks, weights, self._rows[:len(blocks)], strict=True)]

    def matrix(self, data: np.ndarray) -> sp.csc_matrix:
        """The upper triangle (n, n) with these stored entries."""
        return sp.csc_matrix((data, self.rows, self.indptr), shape=(self.n, self.n))


class ShiftedMatrix:
    """A symmetric sparse matrix A and A + diag(shift) for many shifts, without re-forming the sparse sum: the
    upper triangle (what LDL^T reads) or the full matrix (what SuperLU and CG read) with its diagonal entries
    located once."""

    def __init__(self, a: sp.csc_matrix, upper: bool):
        m = _upper(a) if upper else sp.csc_matrix(a)
        m.sort_indices()
        n = m.shape[0]
        col = np.repeat(np.arange(n), np.diff(m.indptr))
        on_diag = np.flatnonzero(m.indices == col)
        if on_diag.size < n:  # columns with no diagonal entry (all-zero Jacobian columns): store explicit zeros
            missing = np.setdiff1d(np.arange(n), col[on_diag])
            coo = sp.coo_matrix((np.concatenate([m.data, np.zeros(missing.size)]),
                                 (np.concatenate([m.indices, missing]), np.concatenate([col, missing]))),
                                shape=m.shape)
            m = coo.tocsc()  # no duplicates, and COO -> CSC keeps the explicit zeros
            m.sort_indices()
            col = np.repeat(np.arange(n), np.diff(m.indptr))
            on_diag = np.flatnonzero(m.indices == col)
        self.matrix, self._diag_pos, self._diag = m, on_diag, m.data[on_diag].copy()

    def diagonal(self) -> np.ndarray:
        """The diagonal of A (n,)."""
        return self._diag.copy()

    def with_shift(self, shift: np.ndarray) -> sp.csc_matrix:
        """A + diag(shift); the returned matrix is re-used by the next call."""
        self.matrix.data[self._diag_pos] = self._diag + shift
        return self.matrix


class ReusedFactorization:
    """The sparse factorisation one solver run keeps between steps, so that LDL^T, CHOLMOD and PARDISO re-use
    their analysis while the matrix keeps its pattern. ``solver``: "auto", "cholesky", "ldl", "cholmod",
    "pardiso" (read the upper triangle, see :attr:`upper`; see :class:`LMSettings`) or "lu" (SuperLU of the
    full matrix, ``permc_spec`` its column ordering).
    ``steady``: the pattern never changes (as in the interior point), so a costlier analysis pays: "cholesky"
    takes PARDISO from ``PARDISO_FROM`` unknowns on (not ``PARDISO_FRESH_FROM``), and a CHOLMOD factor from
    ``METIS_FROM`` on is also offered a nested dissection (:func:`nested_dissection`, about one factorisation's
    cost; CHOLMOD keeps the better of it and its own AMD)."""

    def __init__(self, solver: str = "auto", permc_spec: str = "COLAMD", steady: bool = False):
        self.solver, self.permc_spec, self.steady = solver, permc_spec, bool(steady)
        self.upper = solver not in ("lu", "cg")
        self.factor: LDL | Cholesky | pardiso.Pardiso | None = None

    def __call__(self, a: sp.csc_matrix):
        """Factorise ``a``: its upper triangle when :attr:`upper`, else the full matrix."""
        if self.upper:
            if self.factor is not None and _same_pattern(a, self.factor.pattern):
                return self.factor.update(a)
            kind = resolve_solver(self.solver, a.shape[0], self.steady)
            if kind == "ldl":
                self.factor = LDL(a, upper=True)
            elif kind == "pardiso":
                self.factor = pardiso.Pardiso(a, upper=True)
            else:
                metis = self.steady and a.shape[0] >= METIS_FROM
                self.factor = Cholesky(a, upper=True, ordering=nested_dissection(a) if metis else None)
            return self.factor
        options = {"SymmetricMode": True} if self.permc_spec == "MMD_AT_PLUS_A" else {}
        return splu(a, permc_spec=self.permc_spec, options=options)


class _NormalEquations:
    """The damped normal equations of one LM iteration, ``(J_f^T J_f + lam D_f) dx_f = -J_f^T r``: J_f^T J_f is
    formed once and each trial damping only changes the diagonal.

    With ``dense_tail`` > 0, the free variables among the last ``dense_tail`` columns are eliminated by a Schur
    complement (the sparse block is factorised alone; the small dense block is solved densely).
    """

    def __init__(self, jac: sp.csr_matrix, r: np.ndarray, free: np.ndarray, diag: np.ndarray, cfg: LMSettings,
                 factors: ReusedFactorization):
        n = jac.shape[1]
        jf = jac if free.size == n else jac[:, free]  # free is ascending: all free is every column in order
        self.n, self.free, self.cfg, self.factors = n, free, cfg, factors
        self.d = diag[free]
        self.eps = 1e-15 * (1.0 + self.d.max(initial=0.0))
        self.g = -(jf.T @ r)
        self.nt = int(np.sum(free >= n - cfg.dense_tail)) if cfg.dense_tail and cfg.solver != "cg" else 0
        self.ns = ns = free.size - self.nt  # free is ascending: the tail variables come last
        if self.nt:  # the blocks of J_f^T J_f by themselves: the dense tail's rows never enter the sparse product
            js, jt = jf[:, :ns], jf[:, ns:]
            normal = (js.T @ js).tocsc()
            # C order, as the slices of the whole product were: the dense Schur products' round-off depends on
            # the layout (Fortran order changed the K = 3 slide run from 124 iterations to 293)
            self.a12 = np.ascontiguousarray((js.T @ jt).toarray())
            self.a22 = np.ascontiguousarray((jt.T @ jt).toarray())
        else:
            normal = (jf.T @ jf).tocsc()
        self.sparse = ShiftedMatrix(normal, upper=factors.upper)

    def solve(self, lam: float) -> np.ndarray:
        """The step for damping ``lam``: (n,), zero for the held variables."""
        shift = lam * self.d + self.eps
        ns, g = self.ns, self.g
        a = self.sparse.with_shift(shift[:ns])
        dx = np.zeros(self.n)
        if self.cfg.solver == "cg":
            dx[self.free], _ = cg(a, g, rtol=self.cfg.cg_rtol, maxiter=self.cfg.cg_maxiter,
                                  M=sp.diags(1.0 / a.diagonal()))
            return dx
        factor = self.factors(a)
        if self.nt == 0:
            dx[self.free] = factor.solve(g)
            return dx
        y = factor.solve(np.column_stack([g[:ns], self.a12]))
        schur = self.a22 + np.diag(shift[ns:]) - self.a12.T @ y[:, 1:]
        x2 = np.linalg.solve(schur, g[ns:] - self.a12.T @ y[:, 0])
        dx[self.free[:ns]] = y[:, 0] - y[:, 1:] @ x2
        dx[self.free[ns:]] = x2
        return dx


def levenberg_marquardt(
    fun: ResidualFn,
    x0: np.ndarray,
    *,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    settings: LMSettings | None = None,
    callback: Callable[[int, float], None] | None = None,
    curvature: Callable[[np.ndarray], sp.spmatrix] | None = None,
) -> LMResult:
    """Minimise 1/2 |r(x)|^2 subject to lower <= x <= upper.

    Parameters
    ----------
    fun : callable
        ``fun(x) -> (r, J)`` with r (k,) float and J (k, n) sparse, or J a callable ``J() -> (k, n) sparse``:
        then the Jacobian is made only where a trial step is accepted (a refused trial needs r alone).
    x0 : (n,) float, the start (projected onto the bounds)
    lower, upper : (n,) float, optional bounds (use -inf / inf for none)
    settings : LMSettings
    callback : callable, optional
        ``callback(iteration, cost)`` after every iteration (progress reporting).
    curvature : callable, optional
        ``curvature(x) -> G`` (q, n) sparse: G^T G, a positive semidefinite model of the residuals' curvature
        (sum r_i d2 r_i), is added to J^T J in the normal equations and in the model the damping is judged by.

    Returns
    -------
    LMResult
    """
    cfg = LMSettings() if settings is None else settings
    t0 = time.perf_counter()
    n = x0.size
    lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64)
    hi = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=np.float64)
    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    r, jac = fun(x)
    jac = jac() if callable(jac) else jac
    cost = 0.5 * float(r @ r)
    history = [cost]
    lam = None
    nu = 2.0
    factors = ReusedFactorization(cfg.solver, cfg.permc_spec)
    reason, converged = "iteration limit", False
    it = 0
    for it in range(1, cfg.max_iter + 1):
        if cost <= cfg.cost_target:
            reason, converged, it = "cost target reached", True, it - 1
            break
        g = jac.T @ r
        held = ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
        free = np.flatnonzero(~held)
        if free.size == 0 or np.max(np.abs(g[free]), initial=0.0) <= cfg.gtol:
            reason, converged, it = "gradient below gtol", True, it - 1
            break
        diag = np.asarray(jac.multiply(jac).sum(axis=0)).ravel()
        diag = np.maximum(diag, 1e-12 * max(diag.max(initial=0.0), 1.0))
        if lam is None:
            lam = cfg.lam0
        accepted = False
        if curvature is None:
            model = jac
            normal = _NormalEquations(jac, r, free, diag, cfg, factors)
        else:  # [J; G] and [r; 0]: the gradient stays J^T r, the matrix becomes J^T J + G^T G
            g_model = curvature(x)
            model = sp.vstack([jac, g_model], format="csr")
            normal = _NormalEquations(model, np.concatenate([r, np.zeros(g_model.shape[0])]), free, diag, cfg,
                                      factors)
        for _ in range(30):
            dx = normal.solve(lam)
            x_new = np.clip(x + dx, lo, hi)
            step = x_new - x
            r_new, jac_new = fun(x_new)
            cost_new = 0.5 * float(r_new @ r_new)
            # predicted decrease of the linear model along the projected step
            jstep = model @ step
            predicted = -(g @ step) - 0.5 * float(jstep @ jstep)
            rho = (cost - cost_new) / predicted if predicted > 0 else -1.0
            if cost_new < cost and rho > 0:
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                accepted = True
                break
            lam *= nu
            nu *= 2.0
            if np.max(np.abs(step), initial=0.0) <= cfg.xtol:
                break
        if not accepted:
            reason, converged = "no decrease possible (local minimum at working precision)", True
            break
        decrease = cost - cost_new
        x, r, jac, cost = x_new, r_new, jac_new() if callable(jac_new) else jac_new, cost_new
        history.append(cost)
        if callback is not None:
            callback(it, cost)
        if np.max(np.abs(step), initial=0.0) <= cfg.xtol:
            reason, converged = "step below xtol", True
            break
        if decrease <= cfg.ftol * max(cost + decrease, 1e-300):
            reason, converged = "relative decrease below ftol", True
            break
    else:
        it = cfg.max_iter
    if cost <= cfg.cost_target and not converged:
        reason, converged = "cost target reached", True
    seconds = time.perf_counter() - t0
    log.debug("LM: %s after %d iterations, cost %.3e, %.2fs", reason, it, cost, seconds)
    return LMResult(x, cost, r, it, converged, reason, history, seconds)
