"""Realistic guidewire cases shared by the FEM tests (built-in stiff 0.035" profile)."""

from lumenforce.bench.convergence import random_loads
from lumenforce.core.profiles import get_profile
from lumenforce.sim.load_scenes import vessel_scene

MATERIAL = {"length_mm": 250.0, **get_profile("zipwire-stiff-035").case_fields()}


def guidewire_contact_case(offset_mm: float = 0.0) -> dict:
    """Four wall contacts of a wire pressed through two vessel bends (tip ~30 mm deflected)."""
    scene = vessel_scene()
    return {**scene.material, "contacts": scene.contacts(offset_mm)}


def realistic_load_cases(count: int = 6, seed: int = 3) -> list[list[dict]]:
    """Forward load sets (1-5 point loads) that deflect the tip 20-80 mm from its rest shape."""
    return random_loads(count, seed, min_loads=1)


def points_on(shape, s_values) -> list[dict]:
    """Positions of a solved shape at the arc lengths (nodes are placed there exactly)."""
    import numpy as np

    shape = np.asarray(shape)
    return [{"s_mm": float(s), "x_mm": float(np.interp(s, shape[:, 0], shape[:, 1])),
             "y_mm": float(np.interp(s, shape[:, 0], shape[:, 2]))} for s in s_values]
