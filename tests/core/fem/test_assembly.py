"""Banded assembly and the constrained solve against dense linear algebra."""

import numpy as np
import pytest

from lumenforce.core.fem.assembly import BandedAssembler


def _random_elements(n_el, seed, definite=True):
    rng = np.random.default_rng(seed)
    mats = rng.normal(size=(n_el, 6, 6))
    mats = mats @ mats.transpose(0, 2, 1) if definite else mats + mats.transpose(0, 2, 1)
    return mats


def _dense(asm, mats):
    k = np.zeros((asm.n_dofs, asm.n_dofs))
    for e, dofs in enumerate(asm.element_dofs):
        k[np.ix_(dofs, dofs)] += mats[e]
    return k


@pytest.mark.parametrize("compiled", [False, True], ids=["lapack", "compiled"])
@pytest.mark.parametrize("definite", [True, False])
def test_constrained_banded_solve_matches_dense_elimination(definite, compiled):
    n_nodes = 12
    fixed = np.array([0, 1, 2, 16, 17, 30])
    asm = BandedAssembler(n_nodes, fixed)
    mats = _random_elements(n_nodes - 1, 4, definite) + (30.0 if definite else 0.5) * np.eye(6)
    k = _dense(asm, mats)
    free_eigs = np.linalg.eigvalsh(k[np.ix_(asm.free_mask, asm.free_mask)])
    assert (free_eigs.min() > 0) == definite  # the indefinite case takes the LU fallback
    rng = np.random.default_rng(5)
    rhs = rng.normal(size=(asm.n_dofs, 3))
    values = rng.normal(size=len(fixed))
    x = asm.solve(asm.band(mats), np.asfortranarray(rhs), values, compiled=compiled)
    free = asm.free_mask
    for col in range(3):
        known = np.zeros(asm.n_dofs)
        if col == 0:
            known[fixed] = values
        expected = known.copy()
        expected[free] = np.linalg.solve(k[np.ix_(free, free)],
                                         rhs[free, col] - k[np.ix_(free, ~free)] @ known[~free])
        assert np.allclose(x[:, col], expected, atol=1e-10)


def test_vector_assembly_sums_shared_nodes():
    asm = BandedAssembler(3, np.array([], dtype=int))
    vec = asm.vector(np.ones((2, 6)))
    assert vec.tolist() == [1, 1, 1, 2, 2, 2, 1, 1, 1]
