"""The inverse's typed path (build_case -> BeamCase -> solve_beam -> BeamResult) against the
public dict route it replaced (the case dict in the image frame -> case_to_local -> solve_case
-> result_to_world) on real inverse frames, warm-started frame after frame as the live loop
does: the same iterations, forces and shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lumenforce.core.fem import parse_case, solve_case
from lumenforce.core.fem.frame import (
    BaseFrame,
    beam_result_to_world,
    case_to_local,
    result_to_world,
)
from lumenforce.core.fem.solve import solve_beam
from lumenforce.core.model_prep import (
    MIN_CONTACT_S_MM,
    MeasuredContact,
    MeasuredWire,
    build_case,
    contact_forces_world,
    fit_base_frame,
    material_case,
)
from lumenforce.sim.load_scenes import vessel_scene

SCENE = vessel_scene()
PLACEMENT = BaseFrame((310.0, 140.0), 2.4)  # the wire's base as seen in the image (mm)
REL = 1e-9


def _frames(count: int, seed: int, tip: bool = False) -> list[MeasuredWire]:
    """The vessel scene as a camera sees it, frame after frame: centerline and contacts with
    0.02 mm of noise (every frame its own length and mesh); with `tip`, the wire's end also
    touches a wall (held at the end)."""
    rng = np.random.default_rng(seed)
    arc = np.arange(0.0, SCENE.shape[-1, 0] + 1e-9, 0.25)
    local = np.column_stack([np.interp(arc, SCENE.shape[:, 0], SCENE.shape[:, c])
                             for c in (1, 2)])
    frames = []
    for _ in range(count):
        world = PLACEMENT.points_to_world(local) + rng.normal(0.0, 0.02, local.shape)
        s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(world, axis=0).T))))
        contacts = [MeasuredContact(float(si + rng.normal(0.0, 0.02)),
                                    PLACEMENT.points_to_world(p)[0] + rng.normal(0.0, 0.02, 2),
                                    PLACEMENT.vectors_to_world(n)[0])
                    for si, p, n in zip(SCENE.s_mm, SCENE.contact_xy_mm, SCENE.normals,
                                        strict=True)]
        if tip:
            axis = PLACEMENT.vectors_to_world(
                [math.cos(SCENE.shape[-1, 3]), math.sin(SCENE.shape[-1, 3])])[0]
            contacts.append(MeasuredContact(float(s[-1]), world[-1].copy(), -axis, at_tip=True))
        frames.append(MeasuredWire(world, s, tuple(contacts)))
    return frames


def _dict_case(measured: MeasuredWire, material: dict, kind: str, pinned: frozenset[int],
               initial: dict | None) -> tuple[dict, BaseFrame]:
    """The case as the inverse built it before the typed path: a contract dict in the image
    frame, moved to the base frame by case_to_local (and validated by solve_case)."""
    frame = fit_base_frame(measured.centerline_mm, measured.s_mm,
                           proximal_mm=measured.proximal_mm)
    length = measured.length_mm
    walls, points, seen = [], [], []
    for i, c in enumerate(measured.contacts):
        s_mm = length if c.at_tip else c.s_mm
        if not MIN_CONTACT_S_MM <= s_mm <= length or any(abs(s_mm - s) < 1e-6 for s in seen):
            continue
        seen.append(s_mm)
        item = {"s_mm": float(s_mm), "x_mm": float(c.point_mm[0]), "y_mm": float(c.point_mm[1])}
        if kind == "pinned" or i in pinned:
            points.append(item)
            continue
        item.update(nx=float(c.normal[0]), ny=float(c.normal[1]))
        if c.at_tip:
            item["held"] = True
        walls.append(item)
    world = {**material, "length_mm": length}
    if walls:
        world["contacts"] = walls
    if points:
        world["prescribed"] = points
    case = case_to_local(world, frame)
    if initial is not None:
        case["initial"] = initial
    return case, frame


def _flat(value, key: str = "") -> dict:
    """A nested result dict as {key path: number}."""
    if isinstance(value, dict):
        return {k: v for name, item in value.items() for k, v in _flat(item, f"{key}.{name}")
                .items()}
    if isinstance(value, list):
        return {k: v for i, item in enumerate(value) for k, v in _flat(item, f"{key}[{i}]")
                .items()}
    return {key: value}


def _close(got, want, scale: float) -> None:
    np.testing.assert_allclose(np.ravel(np.asarray(got, float)), np.ravel(np.asarray(want, float)),
                               rtol=REL, atol=REL * scale)


@pytest.mark.parametrize(("kind", "pinned", "tip"), [
    ("wall", frozenset(), False),
    ("wall", frozenset({2}), False),  # a wall contact pinned (the tip rule's fallback)
    ("wall", frozenset(), True),  # a tip held at the wire's end
    ("pinned", frozenset(), False),
])
def test_the_typed_inverse_solve_is_the_dict_route(kind, pinned, tip):
    material = SCENE.material
    typed_start, dict_start = None, None
    for measured in _frames(6, seed=4, tip=tip):
        case, frame, used = build_case(measured, material_case(material, measured.length_mm),
                                       kind, typed_start, pinned=pinned)
        typed = solve_beam(case)
        as_dict, dict_frame = _dict_case(measured, material, kind, pinned, dict_start)
        assert dict_frame == frame
        parsed = parse_case(as_dict)  # the builder's case is the validated dict's
        for name in ("contacts", "prescribed", "loads", "contact_held", "ei_profile"):
            np.testing.assert_array_equal(getattr(case, name), getattr(parsed, name))
        assert bool(case.contact_held.any()) == (tip and kind == "wall")
        reference = solve_case(as_dict)

        assert typed.iterations == reference["iterations"]
        force_scale = max(1e-3, float(np.abs(typed.contact_f_N).max(initial=0.0)),
                          float(np.abs(typed.reaction_f_N).max(initial=0.0)))
        _close(typed.shape, reference["shape"], SCENE.material["length_mm"])
        _close(typed.contact_f_N, [[c["fx_N"], c["fy_N"]] for c in reference["contact_forces"]],
               force_scale)
        _close(typed.contact_xy_mm, [[c["x_mm"], c["y_mm"]] for c in
                                     reference["contact_forces"]], 250.0)
        _close(typed.reaction_f_N, [[r["fx_N"], r["fy_N"]] for r in reference["reactions"]],
               force_scale)
        assert typed.max_stress_MPa == pytest.approx(reference["max_stress_MPa"], rel=REL)
        assert typed.max_stress_s_mm == reference["max_stress_s_mm"]
        got, want = _flat(typed.to_dict()), _flat(reference)  # the same contract dict
        assert got.keys() == want.keys()
        for key, value in want.items():
            if key != ".seconds":
                assert got[key] == pytest.approx(value, rel=REL, abs=REL * force_scale), key

        world, world_dict = beam_result_to_world(typed, frame), result_to_world(reference, frame)
        _close(world.shape, world_dict["shape"], 500.0)
        forces = contact_forces_world(world, measured, used)
        items = world_dict["contact_forces"] + world_dict["reactions"]
        assert len(forces) == len(items) == len(used)
        for got, item in zip(forces, items, strict=True):
            _close([got["fx_N"], got["fy_N"]], [item["fx_N"], item["fy_N"]], force_scale)
        typed_start, dict_start = typed.warm_start(), reference


def test_the_stress_profile_is_per_node_and_peaks_at_max_stress():
    case = {**SCENE.material, "contacts": SCENE.contacts()}
    result = solve_beam(parse_case(case))
    profile = result.stress_MPa
    np.testing.assert_array_equal(profile[:, 0], result.shape[:, 0])
    assert profile[:, 1].max() == result.max_stress_MPa
    assert profile[np.argmax(profile[:, 1]), 0] == result.max_stress_s_mm
    # an element's mean moment is below the larger of its end moments
    d = SCENE.material["diameter_mm"]
    section_modulus = math.pi * d**3 / 32
    mean = np.abs(result.internal[:, 3]) / section_modulus
    assert np.all(np.maximum(profile[:-1, 1], profile[1:, 1]) >= mean * (1 - 1e-12))
