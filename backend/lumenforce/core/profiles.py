"""Built-in guidewire property profiles (flexural rigidity, axial/shear stiffness, tip shape).

Each profile gives the case-dict material fields of the solver contract: an EI table
``(distance_from_tip_mm, EI_Nmm2)`` (piecewise linear, constant beyond its ends), ``ea_N``,
``kga_N``, ``diameter_mm`` and an optional rest-curvature table ``(distance_from_tip_mm, 1/mm)``.

The hydrophilic and coronary profiles are APPROXIMATE engineering estimates, not manufacturer
data: their EI tables come from an assumed linear core-diameter taper of a superelastic nitinol
core (EI = E*pi*d^4/64 with E = 40 GPa) sampled every 10 mm (the paper's test increment near the
tip). The stiff 0.035 in wires carry the shaft flexural moduli measured by three-point bending
in Harrison et al., J Endovasc Ther 2011;18:797 (shaft EI = E*pi*d^4/64, d = 0.889 mm); their
tips were not measured, so each says where its table is measured and where assumed
(`measured_from_tip_mm`). For measured data of your own wire use :mod:`lumenforce.core.bending`
and :mod:`lumenforce.io.profile_csv`. Pure module: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from lumenforce.errors import LumenForceError

NITINOL_E_NMM2 = 4.0e4
"""Young's modulus of austenitic nitinol used for the cores [N/mm^2] (40 GPa, solver default)."""
POISSON_RATIO = 0.33
"""Poisson ratio of nitinol [-]; G = E / (2 (1 + nu))."""
SHEAR_COEFF_CIRCLE = 0.9
"""Timoshenko shear coefficient for a solid circular section [-]."""
INCH_MM = 25.4


def rod_ei_Nmm2(e_Nmm2: float, d_mm: float) -> float:
    """Bending stiffness E*I of a solid round rod, I = pi d^4 / 64 [N mm^2]."""
    return e_Nmm2 * math.pi * d_mm**4 / 64.0


def rod_ea_N(e_Nmm2: float, d_mm: float) -> float:
    """Axial stiffness E*A of a solid round rod, A = pi d^2 / 4 [N]."""
    return e_Nmm2 * math.pi * d_mm**2 / 4.0


def rod_kga_N(e_Nmm2: float, d_mm: float, nu: float = POISSON_RATIO,
              kappa: float = SHEAR_COEFF_CIRCLE) -> float:
    """Shear stiffness kappa*G*A of a solid round rod, G = E / (2 (1 + nu)) [N]."""
    return kappa * e_Nmm2 / (2.0 * (1.0 + nu)) * math.pi * d_mm**2 / 4.0


def rotated_material(material: dict[str, Any], rotation_deg: float) -> dict[str, Any]:
    """The case fields of a wire turned by rotation_deg about its axis, seen in the image
    plane: the angled tip's rest curvature projected into the plane, kappa0 * cos(rotation)
    (0 deg: the tip bends as in the table; 180 deg: to the other side)."""
    table = material.get("rest_curvature")
    if not table:
        return material
    scale = math.cos(math.radians(rotation_deg))
    return {**material, "rest_curvature": [[float(d), float(k) * scale] for d, k in table]}


def tapered_core_ei(tip_core_mm: float, body_core_mm: float, taper_mm: float,
                    e_Nmm2: float = NITINOL_E_NMM2, step_mm: float = 10.0,
                    table_end_mm: float = 500.0) -> tuple[tuple[float, float], ...]:
    """EI table of a core whose diameter grows linearly from the tip to ``taper_mm``, then constant.

    Samples every ``step_mm`` over [0, taper_mm] plus one plateau point at ``table_end_mm``;
    EI values rounded to 0.01 N mm^2. Returns ((distance_from_tip_mm, EI_Nmm2), ...).
    """
    n = max(1, round(taper_mm / step_mm))
    rows = []
    for i in range(n + 1):
        s = taper_mm * i / n
        d = tip_core_mm + (body_core_mm - tip_core_mm) * s / taper_mm
        rows.append((round(s, 6), round(rod_ei_Nmm2(e_Nmm2, d), 2)))
    if table_end_mm > taper_mm:
        rows.append((float(table_end_mm), rows[-1][1]))
    return tuple(rows)


def angled_tip_curvature(bend_deg: float = 45.0, length_mm: float = 15.0,
                         ramp_mm: float = 2.0) -> tuple[tuple[float, float], ...]:
    """Rest-curvature table of a pre-shaped angled tip [distance_from_tip_mm, 1/mm].

    Constant kappa0 = bend / length up to ``length_mm - ramp/2``, then a linear ramp to 0 at
    ``length_mm + ramp/2``, so the integral (total bend) is exactly ``bend_deg``. Positive =
    counterclockwise turn going base -> tip.
    """
    k0 = math.radians(bend_deg) / length_mm
    return ((0.0, k0), (length_mm - ramp_mm / 2.0, k0), (length_mm + ramp_mm / 2.0, 0.0))


@dataclass(frozen=True)
class GuidewireProfile:
    """Material/geometry description of one guidewire model (units mm, N, N mm^2, 1/mm)."""

    name: str
    description: str
    source: str
    diameter_mm: float
    ea_N: float
    kga_N: float | None
    ei_profile: tuple[tuple[float, float], ...]  # (distance_from_tip_mm, EI_Nmm2)
    rest_curvature: tuple[tuple[float, float], ...] = ()  # (distance_from_tip_mm, 1/mm)
    # where the EI table is measured: from this distance from the tip to the table's end (the
    # shaft); nearer the tip it is assumed. None: nothing of it is measured (an estimate).
    measured_from_tip_mm: float | None = None

    @property
    def provenance(self) -> str:
        """Which part of the EI table is measured and which assumed, in words."""
        if self.measured_from_tip_mm is None:
            return "EI estimated along the whole wire (nothing measured)"
        return (f"EI measured from {self.measured_from_tip_mm:g} mm from the tip on (the "
                f"shaft); assumed over the distal {self.measured_from_tip_mm:g} mm")

    def case_fields(self) -> dict:
        """Case-dict keys: ei_profile, ea_N, kga_N, diameter_mm and rest_curvature (if any)."""
        out: dict = {
            "ei_profile": [[float(d), float(ei)] for d, ei in self.ei_profile],
            "ea_N": float(self.ea_N),
            "kga_N": None if self.kga_N is None else float(self.kga_N),
            "diameter_mm": float(self.diameter_mm),
        }
        if self.rest_curvature:
            out["rest_curvature"] = [[float(d), float(k)] for d, k in self.rest_curvature]
        return out


class UnknownProfileError(LumenForceError, KeyError):
    """Raised by :func:`get_profile` for a name not in :data:`PROFILES`."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


_EST = ("APPROXIMATE engineering estimate, not manufacturer or measured data: EI = E*pi*d^4/64 "
        "of an assumed linearly tapered nitinol core (E = 40 GPa); EA = E*A and "
        "kGA = 0.9*G*A (G = E/2.66) of the body core. ")
_HARRISON = ("Plausibility: Harrison et al., J Endovasc Ther 2011;18:797 (three-point bending of "
             "0.035 in stiff wires) report flexural moduli 9.5-158 GPa, i.e. EI ~ 290-4900 N mm^2 "
             "with I of the nominal 0.889 mm section; hydrophilic nitinol wires sit at or below "
             "the low end. ")


def _wire(name: str, description: str, source: str, outer_in: float, tip_core_mm: float,
          body_core_mm: float, taper_mm: float, angled: bool) -> GuidewireProfile:
    return GuidewireProfile(
        name=name, description=description, source=source,
        diameter_mm=round(outer_in * INCH_MM, 3),
        ea_N=round(rod_ea_N(NITINOL_E_NMM2, body_core_mm), 1),
        kga_N=round(rod_kga_N(NITINOL_E_NMM2, body_core_mm), 1),
        ei_profile=tapered_core_ei(tip_core_mm, body_core_mm, taper_mm),
        rest_curvature=angled_tip_curvature() if angled else (),
    )


HARRISON_2011 = ("Harrison GJ, How TV, Vallabhaneni SR, et al. Guidewire stiffness: what's in "
                 "a name? J Endovasc Ther 2011;18:797-801 (three-point bending of 0.035 in "
                 "wires)")
HARRISON_D_MM = 0.889  # the nominal 0.035 in section the moduli refer to
STIFF_TIP_MM = 80.0  # assumed: the soft distal part, over which EI rises to the shaft's
STIFF_TIP_FRACTION = 0.02  # assumed: the tip's EI as a fraction of the shaft's


def _measured_stiff(name: str, label: str, modulus_gpa: float) -> GuidewireProfile:
    """A stiff 0.035 in wire of Harrison et al.: its shaft EI from the measured flexural
    modulus; an assumed linear rise from STIFF_TIP_FRACTION of it at the tip over the distal
    STIFF_TIP_MM (these tips were not measured); EA and kGA of an equivalent solid rod of the
    same modulus (assumed)."""
    e_nmm2 = modulus_gpa * 1e3
    shaft = round(rod_ei_Nmm2(e_nmm2, HARRISON_D_MM), 2)
    tip = round(STIFF_TIP_FRACTION * shaft, 2)
    rows = tuple((d, round(tip + (shaft - tip) * d / STIFF_TIP_MM, 2))
                 for d in (0.0, 20.0, 40.0, 60.0)) + ((STIFF_TIP_MM, shaft), (500.0, shaft))
    return GuidewireProfile(
        name=name,
        description=(f"{label} 0.035 in (0.889 mm) stiff guidewire. Shaft MEASURED: flexural "
                     f"modulus {modulus_gpa:g} GPa (Harrison et al. 2011) -> EI {shaft:g} "
                     f"N mm^2 beyond {STIFF_TIP_MM:g} mm from the tip. Tip APPROXIMATE "
                     f"(assumed, not measured): EI rising linearly from {tip:g} N mm^2 at the "
                     f"tip to the shaft's at {STIFF_TIP_MM:g} mm; straight tip."),
        source=(f"{HARRISON_2011}: {label} {modulus_gpa:g} GPa; shaft EI = E*pi*d^4/64 with "
                f"d = {HARRISON_D_MM} mm. APPROXIMATE parts (assumed): the distal "
                f"{STIFF_TIP_MM:g} mm (tips were not measured; tip EI {STIFF_TIP_FRACTION:.0%} of "
                "the shaft's, linear in between) and EA = E*A, kGA = 0.9*G*A (G = E/2.66) of a "
                "solid rod of that modulus."),
        diameter_mm=HARRISON_D_MM,
        ea_N=round(rod_ea_N(e_nmm2, HARRISON_D_MM), 1),
        kga_N=round(rod_kga_N(e_nmm2, HARRISON_D_MM), 1),
        ei_profile=rows,
        measured_from_tip_mm=STIFF_TIP_MM,
    )


HARRISON_MODULI_GPA = {
    "amplatz-035": ("Amplatz", 9.5),
    "amplatz-stiff-035": ("Amplatz Stiff", 17.0),
    "extra-stiff-035": ("Extra Stiff", 29.2),
    "super-stiff-035": ("Super Stiff", 60.3),
    "ultra-stiff-035": ("Ultra Stiff", 65.4),
    "backup-meier-035": ("Backup Meier", 139.6),
    "lunderquist-extra-stiff-035": ("Lunderquist Extra Stiff", 158.4),
}
"""Flexural modulus (GPa) per wire, as measured by Harrison et al. 2011."""

PROFILES: dict[str, GuidewireProfile] = {
    p.name: p
    for p in (
        _wire(
            "zipwire-stiff-035",
            "Stiff 0.035 in (0.89 mm) hydrophilic nitinol-core guidewire, 45 deg angled tip, like "
            "the Zipwire Stiff of the seed paper. APPROXIMATE: core 0.25 mm at the tip tapering "
            "linearly to 0.65 mm at 150 mm, constant beyond -> EI ~7.7 (tip), ~42 (50 mm), ~140 "
            "(100 mm), ~350 N mm^2 plateau beyond 150 mm. diameter_mm is the outer diameter; "
            "EI/EA/kGA refer to the core only (the polymer jacket is neglected).",
            _EST + "Shape after the seed paper (Razban et al.): rigidity changes sharply within "
            "15 cm of the tip and is constant beyond, tested 0-500 mm (its Fig. EIdistribution "
            "was not available). " + _HARRISON
            + "Plateau 350 N mm^2 = 11.4 GPa on the 0.889 mm section. Tip: ~45 deg bend over "
            "the distal 15 mm (typical angled hydrophilic tip), estimated.",
            0.035, 0.25, 0.65, 150.0, angled=True,
        ),
        _wire(
            "glide-standard-035",
            "Standard (non-stiff) 0.035 in hydrophilic nitinol-core guidewire, 45 deg angled tip. "
            "APPROXIMATE: core 0.20 mm at the tip tapering to 0.50 mm at 120 mm -> EI ~3.1 (tip), "
            "~123 N mm^2 plateau beyond 120 mm. Core-only stiffness; diameter_mm is the outer "
            "diameter.",
            _EST + _HARRISON + "Plateau 123 N mm^2 = 4.0 GPa on the 0.889 mm section, i.e. "
            "softer than the stiff variant by about the 'stiff'/'standard' ratio of "
            "(0.65/0.50)^4 ~ 2.9 (estimated). Tip: ~45 deg over the distal 15 mm, estimated.",
            0.035, 0.20, 0.50, 120.0, angled=True,
        ),
        _wire(
            "coronary-straight-014",
            "Straight-tip 0.014 in (0.36 mm) coronary-type workhorse guidewire with nitinol core. "
            "APPROXIMATE: core 0.10 mm at the tip tapering to 0.28 mm at 200 mm -> EI ~0.2 (tip), "
            "~12 N mm^2 plateau beyond 200 mm. Core-only stiffness (coil/polymer neglected).",
            _EST + "Core diameters are a geometric estimate for a 0.356 mm wire (body core "
            "~80% of the outer diameter, distal core ~0.1 mm); no published EI profile used.",
            0.014, 0.10, 0.28, 200.0, angled=False,
        ),
        *(_measured_stiff(name, label, gpa)
          for name, (label, gpa) in HARRISON_MODULI_GPA.items()),
    )
}
"""Built-in profiles by name."""


ALIASES: dict[str, str] = {
    "stiff-035": "zipwire-stiff-035",
    "standard-035": "glide-standard-035",
    "straight-014": "coronary-straight-014",
}
"""Short names (as trial configs use them) of the built-in profiles."""


def get_profile(name: str) -> GuidewireProfile:
    """Return built-in profile ``name`` (or its short alias); unknown -> UnknownProfileError
    listing the names."""
    try:
        return PROFILES[ALIASES.get(name, name)]
    except KeyError:
        known = ", ".join(sorted([*PROFILES, *ALIASES]))
        raise UnknownProfileError(
            f"unknown guidewire profile {name!r}; known profiles: {known}") from None
