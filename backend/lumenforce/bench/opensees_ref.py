"""Independent OpenSees reference for the PINNED inverse problem (benchmarking only).

Builds a 2D corotational beam model of a straight wire along +x from (0, 0), clamps the base
and imposes the prescribed points' positions with single-point constraints (one Path time
series per pin dof) in load-control increments, then reads the support reactions.
Units: mm, N, N*mm^2. Optional dependency: ``pip install lumenforce[bench]`` (openseespy).

Load path: a straight-line (Linear series) ramp of the pin displacements fails for an axially
stiff wire (EA L^2 / EI >~ 1e7: Newton diverges or lands on a hugely stretched branch), so the
pins follow an unstretched reference curve through the targets with its angle scaled 0 -> 1,
and every Newton increment starts from a predictor built from that curve.

Element choice: without ``kga_N`` an ``elasticBeamColumn`` (Euler-Bernoulli, E=1, A=EA, Iz=EI).
With ``kga_N`` a ``forceBeamColumn`` over an elastic shear section (G=1, alphaY=kGA/EA).
``ElasticTimoshenkoBeam`` is NOT used: OpenSees silently replaces a Corotational transformation
by PDelta for that element, which is wrong at large rotations.
"""

from __future__ import annotations

import atexit
import ctypes
import importlib.util
import os
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np
from scipy.optimize import least_squares

DEFAULT_EA_N = 2.49e4
_INSTALL_HINT = "openseespy is required for the OpenSees reference: pip install lumenforce[bench]"


def _silence_exit_banner() -> None:
    """OpenSees prints "Process 0 Terminating" (to stderr) from a C++ static destructor when
    the process exits, after everything else; point stdout and stderr at /dev/null just before
    that happens so the last line a test run or a benchmark prints stays its own."""
    if getattr(_silence_exit_banner, "done", False):
        return

    def quiet() -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)

    atexit.register(quiet)
    _silence_exit_banner.done = True  # type: ignore[attr-defined]


def load_opensees() -> ModuleType:
    """Import ``openseespy.opensees``; raise ImportError with an install hint if unusable.

    Some openseespy Linux wheels ship libblas.so.3 next to their liblapack but the loader does
    not find it; preloading the bundled copy (RTLD_GLOBAL) makes the import work.
    """
    try:
        import openseespy.opensees as ops

        _silence_exit_banner()
        return ops
    except ImportError as exc:
        raise ImportError(_INSTALL_HINT) from exc
    except RuntimeError:
        pass  # shared-library problem: try the bundled BLAS below
    spec = importlib.util.find_spec("openseespylinux")
    blas = None
    if spec is not None and spec.submodule_search_locations:
        blas = Path(list(spec.submodule_search_locations)[0]) / "lib" / "libblas.so.3"
    if blas is None or not blas.is_file():
        raise ImportError(_INSTALL_HINT + " (openseespy is installed but fails to load)")
    ctypes.CDLL(str(blas), mode=ctypes.RTLD_GLOBAL)
    for name in [m for m in sys.modules if m.startswith(("openseespy", "openseespylinux"))]:
        del sys.modules[name]
    try:
        import openseespy.opensees as ops

        _silence_exit_banner()

        return ops
    except (ImportError, RuntimeError) as exc:
        raise ImportError(_INSTALL_HINT + " (openseespy is installed but fails to load)") from exc


def _check_case(case: dict) -> tuple[float, list[dict]]:
    """Validate the parts of the case this reference supports; return (L_mm, prescribed)."""
    length_mm = float(case["length_mm"])
    if length_mm <= 0.0:
        raise ValueError("length_mm must be positive")
    rest = case.get("rest_curvature")
    if rest and np.any(np.asarray(rest, dtype=float)[:, 1] != 0.0):
        raise ValueError("OpenSees reference supports only a straight wire (no rest_curvature)")
    if case.get("loads") or case.get("contacts"):
        raise ValueError("OpenSees reference solves the pinned problem only (no loads/contacts)")
    prescribed = list(case.get("prescribed") or [])
    if not prescribed:
        raise ValueError("at least one prescribed point is required")
    s_all = np.array([float(p["s_mm"]) for p in prescribed])
    if np.any(s_all <= 0.0) or np.any(s_all > length_mm * (1.0 + 1e-12)):
        raise ValueError("prescribed s_mm must lie in (0, length_mm]")
    if np.any(np.diff(np.sort(s_all)) <= 1e-9 * length_mm):
        raise ValueError("prescribed s_mm values must be distinct")
    return length_mm, prescribed


def mesh_stations(length_mm: float, s_required: list[float], elements: int) -> np.ndarray:
    """Node arc lengths (mm, shape (n+1,)), roughly uniform, containing 0, L and every s_required.

    The ``elements`` budget is split over the intervals between mandatory points in proportion
    to their lengths (largest remainder, at least one element per interval).
    """
    breaks = np.unique(np.concatenate([[0.0, length_mm], np.asarray(s_required, float)]))
    breaks = breaks[breaks <= length_mm]
    seg = np.diff(breaks)
    share = max(int(elements), 1) * seg / length_mm
    counts = np.maximum(np.floor(share).astype(int), 1)
    for i in np.argsort(-(share - np.floor(share))):
        if counts.sum() >= elements:
            break
        counts[i] += 1
    gaps = zip(breaks[:-1], breaks[1:], counts, strict=True)
    nodes = [np.linspace(a, b, c + 1)[:-1] for a, b, c in gaps]
    return np.concatenate([*nodes, [length_mm]])


def _ei_at(case: dict, length_mm: float, s_mm: np.ndarray) -> np.ndarray:
    """EI (N*mm^2) at arc length s: profile given vs distance from the tip, constant beyond ends."""
    prof = np.asarray(case["ei_profile"], dtype=float).reshape(-1, 2)
    prof = prof[np.argsort(prof[:, 0])]
    ei = np.interp(length_mm - s_mm, prof[:, 0], prof[:, 1])
    if np.any(ei <= 0.0):
        raise ValueError("EI must be positive")
    return ei


def _reference_curve(s_pins: np.ndarray, targets: np.ndarray, knots_per_gap: int = 4):
    """Fit an unstretched curve theta(s) (piecewise linear, theta(0)=0) through the targets.

    s_pins: sorted pin arc lengths (mm, shape (n,)); targets: (n, 2) positions (mm). Returns
    ``shape(lam, s) -> (len(s), 3)`` = [x, y, theta] of the curve with its angle scaled by lam
    (theta constant beyond the last pin). Along that family every pin stays consistent with an
    unstretched wire, so the ramp never forces the axially stiff wire into huge compression or
    tension (a straight-line displacement ramp does, and Newton then lands on a wrong branch).
    """
    breaks = np.concatenate([[0.0], s_pins])
    s_knots = np.concatenate([[0.0], *[np.linspace(a, b, knots_per_gap + 1)[1:]
                                       for a, b in zip(breaks[:-1], breaks[1:], strict=True)]])
    pin_idx = knots_per_gap * np.arange(1, len(s_pins) + 1)
    target_c = targets[:, 0] + 1j * targets[:, 1]

    def integrate(s: np.ndarray, theta: np.ndarray) -> np.ndarray:
        half = 0.5 * np.diff(theta)  # exact integral of exp(i theta) for theta linear in s
        seg = np.diff(s) * np.sinc(half / np.pi) * np.exp(1j * (theta[:-1] + half))
        return np.concatenate([[0.0], np.cumsum(seg)])

    def residual(free: np.ndarray, mu: float) -> np.ndarray:
        theta = np.concatenate([[0.0], free])
        miss = (integrate(s_knots, theta)[pin_idx] - target_c) / s_pins[-1]
        return np.concatenate([miss.real, miss.imag, mu * np.diff(theta, 2)])

    gap_angle = np.unwrap(np.angle(np.diff(np.concatenate([[0.0], target_c]))))
    fit = least_squares(residual, np.repeat(gap_angle, knots_per_gap), args=(1e-3,))
    fit = least_squares(residual, fit.x, args=(1e-9,), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    theta_fit = np.concatenate([[0.0], fit.x])

    def shape(lam: float, s: np.ndarray) -> np.ndarray:
        grid, inverse = np.unique(np.concatenate([s_knots, s]), return_inverse=True)
        theta = lam * np.interp(grid, s_knots, theta_fit)
        z = integrate(grid, theta)[inverse[len(s_knots):]]
        return np.column_stack([z.real, z.imag, theta[inverse[len(s_knots):]]])

    return shape


def _build(ops: ModuleType, case: dict, s_nodes: np.ndarray, pins: list[tuple[float, int]],
           displacement: np.ndarray, lams: np.ndarray) -> str:
    """Define nodes, elements, the sp path patterns and the static analysis.

    pins: (s_mm, node tag) per distinct pin; displacement: (n_steps+1, n_pins, 2) imposed
    displacement history (mm) at pseudo-times lams. Returns the element type used.
    """
    length_mm = s_nodes[-1]
    ea_N = float(case.get("ea_N") or DEFAULT_EA_N)
    kga_N = case.get("kga_N")
    ei = _ei_at(case, length_mm, 0.5 * (s_nodes[:-1] + s_nodes[1:]))
    ops.model("basic", "-ndm", 2, "-ndf", 3)
    for k, s in enumerate(s_nodes):
        ops.node(k + 1, float(s), 0.0)
    ops.fix(1, 1, 1, 1)
    ops.geomTransf("Corotational", 1)
    for k, ei_k in enumerate(ei):
        if kga_N is None:
            ops.element("elasticBeamColumn", k + 1, k + 1, k + 2, ea_N, 1.0, float(ei_k), 1)
        else:
            ops.section("Elastic", k + 1, 1.0, ea_N, float(ei_k), 1.0, float(kga_N) / ea_N)
            ops.beamIntegration("Lobatto", k + 1, k + 1, 3)
            ops.element("forceBeamColumn", k + 1, k + 1, k + 2, 1, k + 1)
    tag = 0
    for j, (_s, node) in enumerate(pins):
        for dof in (1, 2):
            tag += 1
            values = displacement[:, j, dof - 1].tolist()
            # hold the last value past lam=1 (time round-off; '-useLast' proved unreliable)
            ops.timeSeries("Path", tag, "-time", *lams.tolist(), 2.0,
                           "-values", *values, values[-1])
            ops.pattern("Plain", tag, tag)
            ops.sp(node, dof, 1.0)  # imposed value = 1.0 * path factor
    ops.constraints("Transformation")  # handles non-homogeneous sp (Plain would not)
    ops.numberer("RCM")
    ops.system("BandGeneral")
    ops.test("NormDispIncr", 1e-12, 100)
    ops.algorithm("Newton")
    ops.integrator("LoadControl", float(lams[1] - lams[0]))  # reset by _march
    ops.analysis("Static")
    return "elasticBeamColumn" if kga_N is None else "forceBeamColumn+ElasticShearSection"


def _march(ops: ModuleType, tags: list[int], predict, n_steps: int, max_halvings: int,
           strain_cap: float) -> int:
    """Advance pseudo-time 0 -> 1 in 1/n_steps increments and return the converged count.

    Before each increment every node is set to ``predict(lam_old, lam_new, u_old)`` (last
    equilibrium plus the reference-curve increment), so Newton starts near the right branch.
    An increment that fails, or converges with an element chord strain above strain_cap (a
    spurious branch), is undone and halved (up to max_halvings times), then grown back.
    """
    unit = 1.0 / (n_steps * 2**max_halvings)  # the sp path knots sit on multiples of unit
    full, size, done, count = n_steps * 2**max_halvings, 2**max_halvings, 0, 0
    xy0 = np.array([ops.nodeCoord(t) for t in tags])
    rest_len = np.linalg.norm(np.diff(xy0, axis=0), axis=1)
    u_eq = np.zeros((len(tags), 3))
    while done < full:
        size = min(size, full - done)
        ops.integrator("LoadControl", size * unit)
        u_try = predict(done * unit, (done + size) * unit, u_eq)
        _set_state(ops, tags, u_try, done * unit)
        ok = ops.analyze(1) == 0
        if ok:
            u_new = np.array([ops.nodeDisp(t) for t in tags])
            chord = np.linalg.norm(np.diff(xy0 + u_new[:, :2], axis=0), axis=1)
            ok = np.max(np.abs(chord / rest_len - 1.0)) <= strain_cap
        if ok:
            u_eq, done, count = u_new, done + size, count + 1
            if size < 2**max_halvings and done % (2 * size) == 0:
                size *= 2
        elif size > 1:
            size //= 2
        else:
            raise RuntimeError(f"OpenSees Newton failed at load factor {done * unit:.6f}")
    _set_state(ops, tags, u_eq, 1.0)
    return count


def _set_state(ops: ModuleType, tags: list[int], u: np.ndarray, lam: float) -> None:
    """Set and commit all nodal displacements (n, 3) and the pseudo-time (undo/predict)."""
    for tag, row in zip(tags, u, strict=True):
        for dof in (1, 2, 3):
            ops.setNodeDisp(tag, dof, float(row[dof - 1]), "-commit")
    ops.setTime(lam)


def solve_pinned_opensees(case: dict, elements: int, *, n_steps: int = 20,
                          max_halvings: int = 6, strain_cap: float = 0.05) -> dict:
    """Solve the pinned inverse problem of ``case`` with OpenSees and return support reactions.

    Returns {"reactions": [{"s_mm", "fx_N", "fy_N", "f_N"}] in case order (force the support
    applies ON the wire = OpenSees nodeReaction), "base_reaction": {"fx_N", "fy_N", "m_Nmm"},
    "seconds" (path set-up + build + analysis wall time), "elements", "element_type",
    "steps" (converged increments)}. The pins follow the angle-scaled reference curve (see
    ``_reference_curve``) plus a linear ramp of its fit residual, in ``n_steps`` increments that
    are halved on trouble (``_march``).
    """
    ops = load_opensees()
    length_mm, prescribed = _check_case(case)
    s_case = np.array([min(float(p["s_mm"]), length_mm) for p in prescribed])
    order = np.argsort(s_case)
    s_nodes = mesh_stations(length_mm, s_case.tolist(), elements)
    pins = [(float(s_case[i]), int(np.argmin(np.abs(s_nodes - s_case[i]))) + 1) for i in order]
    targets = np.array([[float(prescribed[i]["x_mm"]), float(prescribed[i]["y_mm"])]
                        for i in order])
    t0 = time.perf_counter()
    shape = _reference_curve(s_case[order], targets)
    misfit = targets - shape(1.0, s_case[order])[:, :2]
    rest = np.column_stack([s_nodes, np.zeros((len(s_nodes), 2))])
    pin_rows = np.array([node - 1 for _s, node in pins])
    lams = np.linspace(0.0, 1.0, int(n_steps) * 2**max_halvings + 1)
    disp = np.stack([shape(lam, s_nodes[pin_rows])[:, :2] + lam * misfit
                     - rest[pin_rows, :2] for lam in lams])

    def predict(lam_old: float, lam_new: float, u_old: np.ndarray) -> np.ndarray:
        return u_old + shape(lam_new, s_nodes) - shape(lam_old, s_nodes)

    try:
        ops.wipe()
        element_type = _build(ops, case, s_nodes, pins, disp, lams)
        tags = list(range(1, len(s_nodes) + 1))
        steps = _march(ops, tags, predict, int(n_steps), max_halvings, strain_cap)
        ops.reactions()
        by_s = {}
        for s, node in pins:
            fx, fy = ops.nodeReaction(node)[:2]
            by_s[s] = {"s_mm": s, "fx_N": float(fx), "fy_N": float(fy),
                       "f_N": float(np.hypot(fx, fy))}
        bx, by, bm = ops.nodeReaction(1)[:3]
        seconds = time.perf_counter() - t0
    finally:
        ops.wipe()
    reactions = [dict(by_s[float(s)], s_mm=float(p["s_mm"]))
                 for s, p in zip(s_case, prescribed, strict=True)]
    return {"reactions": reactions,
            "base_reaction": {"fx_N": float(bx), "fy_N": float(by), "m_Nmm": float(bm)},
            "seconds": seconds, "elements": len(s_nodes) - 1, "element_type": element_type,
            "steps": steps}
