"""Assembly of element vectors and matrices into global banded form, and the constrained solve.

Three DOFs per node, each element couples six consecutive DOFs, so the global tangent is banded
with half-bandwidth 5. It is symmetric, so only its lower band is assembled (LAPACK pb layout,
ab[i - j, j] = K[i, j]) and solved by banded Cholesky (dpbsv); a tangent that is not positive
definite (a wire in compression past buckling) falls back to banded LU (dgbsv).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgbsv, dpbsv

from ...errors import ConvergenceError
from .kernels import band_cholesky_solve

HALF_BAND = 5
_ROWS = HALF_BAND + 1


class BandedAssembler:
    """Scatter indices for a mesh of n_nodes nodes, and the constrained linear solve."""

    def __init__(self, n_nodes: int, fixed_dofs: np.ndarray) -> None:
        self.n_dofs = n = 3 * n_nodes
        dofs = 3 * np.arange(n_nodes - 1)[:, None] + np.arange(6)[None, :]  # (e, 6)
        self.element_dofs = dofs
        self._vector_index = dofs.ravel()
        a, b = np.tril_indices(6)
        self._lower_pairs = (a, b)
        rows = dofs[:, a] - dofs[:, b]
        self._band_index = (rows * n + dofs[:, b]).ravel()
        self.fixed = np.asarray(fixed_dofs, dtype=int)
        self.free_mask = np.ones(n, dtype=bool)
        self.free_mask[self.fixed] = False
        # band entries K[i, c] of the fixed columns and rows, |i - c| <= HALF_BAND, i != c
        offsets = np.concatenate([np.arange(-HALF_BAND, 0), np.arange(1, HALF_BAND + 1)])
        near = self.fixed[:, None] + offsets[None, :]
        valid = (near >= 0) & (near < n)
        owner = np.broadcast_to(np.arange(len(self.fixed))[:, None], near.shape)[valid]
        fixed_b = np.broadcast_to(self.fixed[:, None], near.shape)[valid]
        near = near[valid]
        low, high = np.maximum(near, fixed_b), np.minimum(near, fixed_b)
        self._coupling = (low - high, high)  # where K[near, fixed] is stored
        self._col_rows, self._col_owner = near, owner

    def vector(self, element_vectors: np.ndarray) -> np.ndarray:
        """Sum (e, 6) element vectors into a global vector."""
        return np.bincount(self._vector_index, element_vectors.ravel(), minlength=self.n_dofs)

    def band(self, element_matrices: np.ndarray) -> np.ndarray:
        """Sum the lower triangles of (e, 6, 6) element matrices into (6, n) pb band storage."""
        a, b = self._lower_pairs
        flat = np.bincount(self._band_index, element_matrices[:, a, b].ravel(),
                           minlength=_ROWS * self.n_dofs)
        return flat.reshape(_ROWS, self.n_dofs)

    @staticmethod
    def add_diagonal(band: np.ndarray, dofs: np.ndarray, values: np.ndarray) -> None:
        np.add.at(band[0], dofs, values)

    def solve(self, band: np.ndarray, rhs: np.ndarray, fixed_values: np.ndarray, *,
              compiled: bool = False) -> np.ndarray:
        """Solve K x = rhs[:, j] with x[fixed] = fixed_values (column 0) or 0 (the others).

        rhs: (n, m), Fortran order. The fixed DOFs' columns move to the right-hand side and
        their rows become identity rows; band and rhs are overwritten. compiled: the banded
        Cholesky of kernels.py instead of LAPACK's dpbsv (same factorisation, no per-call
        overhead); either falls back to banded LU when K is not positive definite.
        """
        if len(self.fixed):
            coupling = band[self._coupling]
            rhs[:, 0] -= np.bincount(self._col_rows, coupling * fixed_values[self._col_owner],
                                     minlength=self.n_dofs)
            band[self._coupling] = 0.0
            band[0, self.fixed] = 1.0
            rhs[self.fixed, :] = 0.0
            rhs[self.fixed, 0] = fixed_values
        lu_band = None
        if not np.all(band[0] > 0):
            lu_band = self._general_band(band)
        else:
            saved = band.copy()
            if compiled:
                x = rhs.copy(order="F")
                info = band_cholesky_solve(band, x)
            else:
                _, x, info = dpbsv(band, rhs.copy(order="F"), lower=1, overwrite_ab=1,
                                   overwrite_b=1)
            if info == 0:
                return x
            lu_band = self._general_band(saved)
        _, _, x, info = dgbsv(HALF_BAND, HALF_BAND, lu_band, rhs, overwrite_ab=1, overwrite_b=1)
        if info != 0:
            raise ConvergenceError(f"singular tangent stiffness (LAPACK dgbsv info={info})")
        return x

    def _general_band(self, lower: np.ndarray) -> np.ndarray:
        """gbsv storage (16, n) of the symmetric matrix held in lower pb storage."""
        n = self.n_dofs
        full = np.zeros((3 * HALF_BAND + 1, n), order="F")
        diag_row = 2 * HALF_BAND
        for k in range(_ROWS):
            full[diag_row + k, : n - k] = lower[k, : n - k]  # K[j + k, j]
            full[diag_row - k, k:] = lower[k, : n - k]  # K[j, j + k]
        return full
