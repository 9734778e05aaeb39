"""Sparse Cholesky factorisation by Intel oneMKL PARDISO, through ctypes (the optional ``mkl`` package).

PARDISO factorises a symmetric positive definite matrix (its type 2) from the upper triangle by rows, with its own
METIS nested-dissection ordering, in parallel. On the relaxation's interior-point matrix at 1e5 nodes (198,469
unknowns, 3.0e7 entries in the factor) one numerical factorisation took 0.54-0.78 s against CHOLMOD's 2.2-2.5 s
in the same period. :func:`available` says whether the library loads (it does not on machines without MKL, such
as ARM ones); :func:`hexframe.optim.factorize` falls back to CHOLMOD then.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import glob
import os
import site
import sys
import weakref

import numpy as np
import scipy.sparse as sp

__all__ = ["Pardiso", "available"]

_SPD = 2  # PARDISO's matrix type: real symmetric positive definite
_ANALYSIS, _NUMERIC, _SOLVE, _RELEASE = 11, 22, 33, -1
_I32 = ctypes.POINTER(ctypes.c_int32)


@functools.cache
def _library() -> ctypes.CDLL | None:
    """MKL's single dynamic library, from the environment's ``lib`` (where the ``mkl`` wheel puts it) or the
    system's; None when there is none that loads."""
    found = ctypes.util.find_library("mkl_rt")
    candidates = [path for where in (sys.prefix, site.USER_BASE or "")
                  for path in sorted(glob.glob(os.path.join(where, "lib", "libmkl_rt.so*")), key=len)]
    for path in candidates + ([found] if found else []):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        if all(hasattr(lib, name) for name in ("pardiso", "pardisoinit", "MKL_Get_Max_Threads")):
            lib.pardiso.restype = None
            lib.pardisoinit.restype = None
            lib.MKL_Get_Max_Threads.restype = ctypes.c_int
            _no_spinning(os.path.dirname(path))
            return lib
    return None


def _no_spinning(where: str) -> None:
    """Let Intel's OpenMP threads sleep as soon as a parallel region ends (``KMP_BLOCKTIME`` 0) unless the user
    set ``KMP_BLOCKTIME``: by default they spin for 200 ms, and on two cores the spinning thread took the core
    that numpy needed next (the hex 70 x 70 relaxation took 32.7 s instead of 24.0)."""
    if "KMP_BLOCKTIME" in os.environ:
        return
    for path in sorted(glob.glob(os.path.join(where, "libiomp5.so*")), key=len) + ["libiomp5.so"]:
        try:
            omp = ctypes.CDLL(path)
        except OSError:
            continue
        if hasattr(omp, "kmp_set_blocktime"):
            omp.kmp_set_blocktime(ctypes.c_int(0))
            return


def available() -> bool:
    """Whether MKL's PARDISO can be loaded here."""
    return _library() is not None


def _call(lib: ctypes.CDLL, pt: np.ndarray, phase: int, n: int, a: np.ndarray, ia: np.ndarray, ja: np.ndarray,
          iparm: np.ndarray, b: np.ndarray | None = None, x: np.ndarray | None = None, nrhs: int = 1) -> None:
    one, zero = ctypes.c_int32(1), ctypes.c_int32(0)
    error = ctypes.c_int32(0)
    dummy = np.zeros(1)
    bb = dummy if b is None else b
    xx = dummy if x is None else x
    lib.pardiso(pt.ctypes.data_as(ctypes.c_void_p), ctypes.byref(one), ctypes.byref(one),
                ctypes.byref(ctypes.c_int32(_SPD)), ctypes.byref(ctypes.c_int32(phase)),
                ctypes.byref(ctypes.c_int32(n)), a.ctypes.data_as(ctypes.c_void_p), ia.ctypes.data_as(_I32),
                ja.ctypes.data_as(_I32), None, ctypes.byref(ctypes.c_int32(nrhs)), iparm.ctypes.data_as(_I32),
                ctypes.byref(zero), bb.ctypes.data_as(ctypes.c_void_p), xx.ctypes.data_as(ctypes.c_void_p),
                ctypes.byref(error))
    if error.value != 0:
        what = {-4: "the matrix is not positive definite (zero or negative pivot)", -2: "not enough memory"}
        raise np.linalg.LinAlgError(f"PARDISO phase {phase}: error {error.value}: "
                                    f"{what.get(error.value, 'see the MKL PARDISO documentation')}")


def _release(lib: ctypes.CDLL, pt: np.ndarray, n: int, ia: np.ndarray, ja: np.ndarray, iparm: np.ndarray) -> None:
    if pt.any():
        _call(lib, pt, _RELEASE, n, np.zeros(1), ia, ja, iparm)


class Pardiso:
    """PARDISO's factorisation of a symmetric positive definite (n, n) matrix given by its upper triangle (CSC,
    every diagonal entry stored) or in full; the same interface as :class:`hexframe.optim.LDL`. The analysis
    (ordering and symbolic factorisation) is done once; :meth:`update` re-does only the numerical part."""

    def __init__(self, a: sp.spmatrix, upper: bool = False):
        lib = _library()
        if lib is None:
            raise RuntimeError("PARDISO: MKL's runtime library (libmkl_rt) is not installed")
        u = sp.csc_matrix(a if upper else sp.triu(a))
        if not u.has_sorted_indices:  # a sorted copy: the caller's matrix is left as it was
            u = u.sorted_indices()
        n = u.shape[0]
        self.pattern = (u.indptr.copy(), u.indices.copy())
        # the same entries by rows (CSR of the upper triangle), and where each comes from in u.data
        by_rows = sp.csc_matrix((np.arange(u.nnz, dtype=np.float64), u.indices, u.indptr), shape=u.shape).tocsr()
        by_rows.sort_indices()
        first = by_rows.indices[by_rows.indptr[:-1].clip(max=max(by_rows.nnz - 1, 0))]
        if np.any(np.diff(by_rows.indptr) == 0) or np.any(first != np.arange(n)):
            raise ValueError("PARDISO: every diagonal entry must be stored")
        self._order = by_rows.data.astype(np.int64)
        self._ia = by_rows.indptr.astype(np.int32)
        self._ja = by_rows.indices.astype(np.int32)
        self._n, self._lib = n, lib
        self._pt = np.zeros(64, dtype=np.int64)  # PARDISO's handle: 64 pointers, zero before the first call
        self._iparm = np.zeros(64, dtype=np.int32)
        lib.pardisoinit(self._pt.ctypes.data_as(ctypes.c_void_p), ctypes.byref(ctypes.c_int32(_SPD)),
                        self._iparm.ctypes.data_as(_I32))
        self._iparm[34] = 1  # zero-based indices
        self._iparm[7] = 0  # no iterative refinement (a definite factor needs none; two steps tripled the solve)
        # bitwise the same factor on every run (CNR mode, for the threads MKL runs): without it two factorisations
        # of one matrix differed in the last bits, and the optimisers' paths with them; it made the solves slower
        # (0.30 s against 0.12 s at 2e5 unknowns), not the factorisations
        self._iparm[33] = max(int(lib.MKL_Get_Max_Threads()), 1)
        # the two-level factorisation: with CNR still bitwise reproducible (four factorisations of one matrix gave
        # the same solution bit for bit), its solves 2.5x faster (0.095 s against 0.25 s at 301,471 unknowns, the
        # rationalisation's free 1e5-node pass) and its numerical factorisation as fast (1.2-2.1 s either way)
        self._iparm[23] = 1
        self._finalizer = weakref.finalize(self, _release, lib, self._pt, n, self._ia, self._ja, self._iparm)
        self._a = np.ascontiguousarray(u.data[self._order], dtype=np.float64)
        _call(lib, self._pt, _ANALYSIS, n, self._a, self._ia, self._ja, self._iparm)
        _call(lib, self._pt, _NUMERIC, n, self._a, self._ia, self._ja, self._iparm)

    def update(self, u: sp.csc_matrix) -> Pardiso:
        """This factorisation, re-done for the upper triangle ``u`` of :attr:`pattern` (other values)."""
        self._a = np.ascontiguousarray(u.data[self._order], dtype=np.float64)
        _call(self._lib, self._pt, _NUMERIC, self._n, self._a, self._ia, self._ja, self._iparm)
        return self

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x with A x = b, for b (n,) or (n, k)."""
        rhs = np.array(b, dtype=np.float64, order="F", ndmin=2).reshape(b.shape[0], -1)
        x = np.zeros_like(rhs, order="F")
        _call(self._lib, self._pt, _SOLVE, self._n, self._a, self._ia, self._ja, self._iparm, rhs, x, rhs.shape[1])
        return x.ravel() if b.ndim == 1 else x
