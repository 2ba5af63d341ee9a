"""The matrix exponential of small matrices, numpy only (a run imports no scipy): :func:`expm` of one,
:func:`expm_many` of a stack, both by scaling and squaring with the [13/13] Pade approximant (Higham 2005).

The ZOH discretisations of :mod:`dobdrive.agent.discretize` are built on them.
"""

from __future__ import annotations

import numpy as np

from dobdrive.agent.errors import InputError

__all__ = ["expm", "expm_many"]


# Pade(13) coefficients and its scaling threshold theta_13 (Higham, "The scaling and squaring method for the matrix
# exponential revisited", SIAM J. Matrix Anal. Appl. 26(4), 2005, Table 2.3 / eq. 2.1)
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0, 129060195264000.0,
           10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def expm(a_matrix: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small square matrix: scaling and squaring with the [13/13] Pade approximant.

    The algorithm scipy's ``expm`` builds on (Higham 2005), without its
    lower-degree shortcuts: for the 5x5 to 9x9 matrices of the plants and
    filters it is accurate to a few units of roundoff in ``|e^A|`` (tested
    against ``scipy.linalg.expm``), and it keeps scipy out of a run's imports.
    """
    a = np.asarray(a_matrix, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise InputError(f"expm: needs a square matrix (got shape {a.shape})")
    if not np.all(np.isfinite(a)):
        raise InputError("expm: the matrix must be finite")
    norm = float(np.linalg.norm(a, 1))
    squarings = max(0, int(np.ceil(np.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    a = a / 2.0**squarings
    result = _pade13(a)
    for _ in range(squarings):
        result = result @ result
    return result


def _pade13(a: np.ndarray) -> np.ndarray:
    """The [13/13] Pade approximant of e^A for a scaled matrix, or a stack of them (shape (..., n, n))."""
    b = _PADE13
    identity = np.eye(a.shape[-1])
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * identity)
    v = a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * identity
    return np.linalg.solve(v - u, v + u)


def expm_many(matrices: np.ndarray) -> np.ndarray:
    """:func:`expm` of a stack of small square matrices (shape (count, n, n)), vectorised over the stack.

    Each matrix gets the scaling :func:`expm` would give it alone and the same
    Pade [13/13] approximant; the products run on the whole stack (so a result
    may differ from :func:`expm`'s in the last bits, not more).
    """
    a = np.asarray(matrices, dtype=float)
    if a.ndim != 3 or a.shape[1] != a.shape[2]:
        raise InputError(f"expm_many: needs a stack of square matrices (got shape {a.shape})")
    if not np.all(np.isfinite(a)):
        raise InputError("expm_many: the matrices must be finite")
    if a.shape[0] == 0:
        return a.copy()
    norms = np.abs(a).sum(axis=1).max(axis=1)  # the 1-norm of each matrix
    squarings = np.zeros(len(a), dtype=np.int64)
    big = norms > _THETA13
    squarings[big] = np.ceil(np.log2(norms[big] / _THETA13)).astype(np.int64)
    a = a / (2.0 ** squarings)[:, None, None]
    result = _pade13(a)
    for done in range(int(squarings.max())):
        more = squarings > done
        if more.all():
            result = result @ result
        else:
            result[more] = result[more] @ result[more]
    return result
