"""The simulator's compiled kernels (sim/wall_kernel plus the solver's elements) against its
numpy reference: the same residual, wall forces and tangent term by term on a wire pressed
into the arch with friction, and the same equilibria step by step."""

import dataclasses

import numpy as np
import pytest

from lumenforce.core.fem.assembly import BandedAssembler
from lumenforce.core.profiles import get_profile
from lumenforce.sim.navigation import GuidewireSimulator, NavigationSettings, _contact_points
from lumenforce.sim.phantom_library import get_phantom

PHANTOM = get_phantom("aortic-arch")
WIRE = get_profile("stiff-035").case_fields()


def _simulator(kernels: str, mu: float = 0.05) -> GuidewireSimulator:
    return GuidewireSimulator(PHANTOM, WIRE, NavigationSettings(mu=mu, kernels=kernels))


@pytest.fixture(scope="module")
def over_the_arch():
    """The wire pushed 170 mm (over the arch, several wall contacts)."""
    sim = _simulator("compiled")
    sim.step(170.0, 0.0)
    return sim


@pytest.mark.parametrize("mu", [0.0, 0.05, 0.3])
def test_the_compiled_system_is_the_reference_term_by_term(over_the_arch, mu):
    sim = over_the_arch
    sim.settings = dataclasses.replace(sim.settings, mu=mu)
    state = sim.state
    model = sim._model(state.insertion_mm + 0.4, 20.0)
    xy, psi, previous = sim._predict(state, model)
    # a slip of every point since "previous", so that friction is exercised in both directions
    previous = _contact_points(previous) + np.array([0.03, -0.02])
    asm = BandedAssembler(model.n_nodes, np.array([0, 1, 2]))
    ref_residual, ref_force, ref_tangent = sim._system_numpy(model, xy, psi, previous, asm)
    residual, force, tangent = sim._system_compiled(model, xy, psi, previous, asm)
    active = np.abs(ref_force).sum(axis=1) > 0
    assert 5 <= active.sum() < len(active)  # touching here and there, free elsewhere
    assert np.array_equal(np.abs(force).sum(axis=1) > 0, active)
    # normals are float32 in the reference (the grid's dtype) and float64 here: 1e-6 relative
    scale = np.abs(ref_force).max()
    assert np.abs(force - ref_force).max() <= 1e-6 * scale
    assert np.abs(residual - ref_residual).max() <= 1e-6 * max(scale, 1.0)
    ref_band, band = ref_tangent(), tangent()
    assert np.abs(band - ref_band).max() <= 1e-6 * np.abs(ref_band).max()


def test_compiled_and_reference_steps_reach_the_same_equilibria():
    compiled, reference = _simulator("compiled"), _simulator("numpy")
    for length in (20.0, 60.0, 100.0, 140.0, 150.0, 150.8):
        a, b = compiled.step(length, 0.0), reference.step(length, 0.0)
        reference.state = compiled.state = a  # each step from the same state
        if len(b.point_force_N):
            assert abs(np.abs(a.point_force_N).sum() - np.abs(b.point_force_N).sum()) <= (
                1e-4 * np.abs(b.point_force_N).sum())
        assert np.abs(a.xy - b.xy).max() < 1e-4  # mm
        assert np.abs(a.psi - b.psi).max() < 1e-5  # rad
    assert len(a.point_force_N) > 0


def test_unknown_kernels_are_refused_by_name():
    with pytest.raises(ValueError, match="'fortran'"):
        GuidewireSimulator(PHANTOM, WIRE, NavigationSettings(kernels="fortran"))
