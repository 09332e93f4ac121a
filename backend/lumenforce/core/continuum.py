"""Independent continuum reference solver for the planar Reissner beam (validates the FEM).

Multiple shooting on (x, y, theta, m) with the internal force n piecewise constant between
point forces (`continuum_shoot`): unknowns are the base moment, the prescribed-point reactions,
a multiplier and an arc length per wall contact and the state at every shooting node. Nodes sit
at profile breakpoints, loads and prescribed points (so every piece is smooth) and at most
_H_MAX_MM apart; Newton uses the exact Jacobian from the variational equations. Large
deflections are reached by continuation from the rest shape: (1) loads ramp up while springs
of growing stiffness pull the prescribed points towards their targets, (2) the springs become
hard constraints, (3) the walls are moved in (touching at the first-guess arc lengths, or where
they would first touch) and the contact arc lengths are freed.
"""

from __future__ import annotations

import time

import numpy as np

from lumenforce.core.continuum_shoot import Beam, ShootingSystem

_H_MAX_MM = 5.0
_SPRING_DECADES = 7.0
_PATH_TOL = 1e-8  # scaled residual accepted on intermediate continuation steps


def _profile(rows, name: str, default: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """[[distance_from_tip_mm, value], ...] -> ascending distances and values."""
    if rows is None or len(rows) == 0:
        if default is None:
            raise ValueError(f"continuum: {name} is required")
        return np.array([0.0]), np.array([float(default)])
    arr = np.asarray(rows, dtype=float).reshape(-1, 2)
    arr = arr[np.argsort(arr[:, 0], kind="stable")]
    return arr[:, 0], arr[:, 1]


def _build(case: dict, rtol: float) -> ShootingSystem:
    """Parse the case dict (same schema as the FEM) into a ShootingSystem."""
    length = float(case["length_mm"])
    ei_d, ei_v = _profile(case.get("ei_profile"), "ei_profile")
    if length <= 0.0 or np.any(ei_v <= 0.0):
        raise ValueError("continuum: length_mm and ei_profile values must be positive")
    k0_d, k0_v = _profile(case.get("rest_curvature"), "rest_curvature", 0.0)
    ea, kga = case.get("ea_N"), case.get("kga_N")
    beam = Beam(length, ei_d, ei_v, k0_d, k0_v, 1.0 / ea if ea else 0.0, 1.0 / kga if kga else 0.0)
    loads, pres, cons = (case.get(k) or [] for k in ("loads", "prescribed", "contacts"))
    for item in [*loads, *pres, *cons]:
        if not 0.0 <= float(item["s_mm"]) <= length:
            raise ValueError(f"continuum: s_mm={item['s_mm']} outside [0, {length}]")
    if any(float(p["s_mm"]) <= 0.0 for p in pres):
        raise ValueError("continuum: a prescribed point at the clamped base is redundant")
    pts = sorted([(0.0, 0.0, 0.0)] + [(float(p["s_mm"]), float(p["x_mm"]), float(p["y_mm"]))
                                      for p in pres])
    for (s1, x1, y1), (s2, x2, y2) in zip(pts, pts[1:], strict=False):
        if not ea and np.hypot(x2 - x1, y2 - y1) > (s2 - s1) * (1.0 + 1e-12):
            raise ValueError(f"continuum: prescribed point at s={s2} mm is out of reach of an "
                             "inextensible wire (chord longer than arc)")
    key = [*beam.breakpoints_mm(), length]
    key += [float(q["s_mm"]) for q in [*loads, *pres] if float(q["s_mm"]) > 0.0]
    key_s = np.sort(key)
    nodes: list[float] = []
    start = 0.0
    for end in key_s[np.concatenate([[True], np.diff(key_s) > 1e-9])]:  # merge near-duplicates
        pieces = max(1, int(np.ceil((end - start) / _H_MAX_MM - 1e-9)))
        nodes += list(start + (end - start) * np.arange(1, pieces + 1) / pieces)
        start = end
    fixed = np.array(nodes)
    node_of = lambda s: 1 + int(np.argmin(np.abs(fixed - float(s))))  # noqa: E731
    load_list = [(node_of(q["s_mm"]) if float(q["s_mm"]) > 0.0 else 0,
                  np.array([float(q.get("fx_N", 0.0)), float(q.get("fy_N", 0.0))]))
                 for q in loads]
    pres_xy = np.array([[float(p["x_mm"]), float(p["y_mm"])] for p in pres]).reshape(-1, 2)
    con_p = np.array([[float(c["x_mm"]), float(c["y_mm"])] for c in cons]).reshape(-1, 2)
    con_n = np.array([[float(c["nx"]), float(c["ny"])] for c in cons]).reshape(-1, 2)
    norm = np.linalg.norm(con_n, axis=1, keepdims=True)
    if np.any(norm == 0.0):
        raise ValueError("continuum: contact normals must be nonzero")
    sy = ShootingSystem(beam, fixed, load_list, [node_of(p["s_mm"]) for p in pres], pres_xy,
                        con_p, con_n / norm, rtol)
    sy.s_guess = np.clip([float(c["s_mm"]) for c in cons], 1e-6 * length, length)
    sy.s_fix = sy.s_guess.copy()
    return sy


def _newton(sy: ShootingSystem, z: np.ndarray, tol: float, max_iter: int = 40):
    """Damped Newton on the scaled equations; (z, iterations) or None when it fails."""
    try:
        r, jac = sy.evaluate(z)
    except ValueError:
        return None
    ith = sy.ng + 2 + 4 * np.arange(sy.nf)
    for it in range(max_iter):
        sy.iterations += 1
        rn = float(np.max(np.abs(r)))
        if not np.isfinite(rn):
            return None
        if rn <= 1e-3 * tol:
            return z, it
        try:
            step = np.linalg.solve(jac, -r) * sy.z_scale
        except np.linalg.LinAlgError:
            return None
        alpha = min(1.0, 0.5 / max(float(np.max(np.abs(step[ith]))), 1e-300))
        norm0, accepted = float(np.linalg.norm(r)), False
        while alpha > 1e-3 and not accepted:
            zt = z + alpha * step
            zt[sy.i_s] = np.clip(zt[sy.i_s], 1e-6 * sy.length, sy.length)
            try:
                rt, jt = sy.evaluate(zt)
                accepted = bool(np.linalg.norm(rt) <= (1.0 - 1e-4 * alpha) * norm0)
            except ValueError:
                accepted = False
            alpha = alpha if accepted else 0.5 * alpha
        if not accepted:
            return (z, it) if rn <= tol else None
        small = float(np.max(np.abs(alpha * step) / sy.z_scale)) < 1e-3 * tol
        z, r, jac = zt, rt, jt
        if small and float(np.max(np.abs(r))) <= tol:
            return z, it + 1
    return (z, max_iter) if float(np.max(np.abs(r))) <= tol else None


def _march(sy: ShootingSystem, z: np.ndarray, apply, tol: float, dt: float) -> np.ndarray:
    """Continuation in t from 0 (z solves apply(0)) to 1 with adaptive steps and a predictor.

    Intermediate steps are solved to _PATH_TOL only; the end point (t = 1) to tol.
    """
    t, z_old, t_old = 0.0, None, 0.0
    while t < 1.0:
        t_new = min(1.0, t + dt)
        apply(t_new)
        out, tol_t = None, tol if t_new >= 1.0 else max(tol, _PATH_TOL)
        if z_old is not None:  # secant predictor
            out = _newton(sy, z + (z - z_old) * (t_new - t) / (t - t_old), tol_t, 15)
        out = out or _newton(sy, z, tol_t, 15)
        if out is None:
            dt *= 0.5
            if dt < 2e-3:
                raise ValueError(f"continuum: continuation stalled at t={t:.4g} (no convergence)")
            continue
        z_old, t_old, z, t = z, t, out[0], t_new
        dt = min(2.0 * dt, 1.0)
    return z


def _shape(sy: ShootingSystem, z: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """[[s, x, y, theta], ...] (mm, rad) at arc lengths `grid` (dense integration)."""
    return np.column_stack([grid, sy.dense_states(z, grid)[:, :3]])


def _initial(sy: ShootingSystem) -> np.ndarray:
    """Straight unloaded configuration (solves the rest problem up to rest curvature)."""
    z = np.zeros(sy.nz)
    z[sy.i_s] = sy.s_fix
    z[sy.ng::4] = sy.nodes[1:]
    return z


def _from_guess(sy: ShootingSystem, case: dict, guess: dict) -> np.ndarray | None:
    """Starting vector from an earlier result of either solver (None if unusable); forces it
    lacks (count mismatch) start at zero, contacts then at the case's first-guess s."""
    try:
        shape = np.asarray(guess["shape"], float)[:, :4]
        reac, conf = guess.get("reactions") or [], guess.get("contact_forces") or []
        if len(reac) != sy.nj:
            reac = [{"s_mm": sy.nodes[q], "fx_N": 0.0, "fy_N": 0.0} for q in sy.pres_node]
        if len(conf) != sy.nk:
            conf = [{"s_mm": s, "fx_N": 0.0, "fy_N": 0.0} for s in sy.s_guess]
        s_c = np.clip([float(c["s_mm"]) for c in conf], 1e-6 * sy.length, sy.length)
        pts = [(float(q["s_mm"]), float(q.get("fx_N", 0.0)), float(q.get("fy_N", 0.0)))
               for q in [*(case.get("loads") or []), *reac, *conf]]
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    at = lambda s, c: np.interp(s, shape[:, 0], shape[:, c])  # noqa: E731
    z = np.zeros(sy.nz)
    z[sy.i_s] = s_c
    for q, s in enumerate(sy.nodes):  # moment from statics of the guessed forces
        m = sum((at(sf, 1) - at(s, 1)) * fy - (at(sf, 2) - at(s, 2)) * fx
                for sf, fx, fy in pts if sf > s)
        if q == 0:
            z[0] = m
        else:
            z[sy.i_node(q):sy.i_node(q) + 4] = [at(s, 1), at(s, 2), at(s, 3), m]
    for j, rj in enumerate(reac):
        z[1 + 2 * j:3 + 2 * j] = [float(rj["fx_N"]), float(rj["fy_N"])]
    for k, ck in enumerate(conf):
        z[sy.i_s[k] - 1] = np.array([ck["fx_N"], ck["fy_N"]], dtype=float) @ sy.con_n[k]
    sy.s_fix = s_c
    return z


def _set_nu(sy: ShootingSystem):
    """Homotopy setter: nu moves targets / walls from their start offsets (0) to final (1)."""
    return lambda t: setattr(sy, "nu", t)


def _final_modes(sy: ShootingSystem) -> None:
    sy.mu, sy.nu, sy.pres_mode = 1.0, 1.0, "on" if sy.nj else "off"
    sy.con_mode = ["fixed" if s >= sy.length else "free" for s in sy.s_fix]


def _closest(sy: ShootingSystem, z: np.ndarray) -> np.ndarray:
    """Arc length (mm) of the wire point closest to (deepest behind) each wall."""
    grid = np.linspace(0.0, sy.length, 2001)
    gap = _shape(sy, z, grid)[:, 1:3] @ sy.con_n.T - np.sum(sy.con_p * sy.con_n, axis=1)
    return np.maximum(grid[np.argmin(gap, axis=0)], grid[1])


def _seat(sy: ShootingSystem, z: np.ndarray, s_c: np.ndarray, mode: str) -> np.ndarray:
    """Move the contacts to arc lengths s_c; con_off = the present wall gaps there."""
    gap = _shape(sy, z, s_c)[:, 1:3] - sy.con_p
    z = z.copy()
    z[sy.i_s] = s_c
    sy.s_fix, sy.con_mode = s_c, [mode if s < sy.length else "fixed" for s in s_c]
    sy.con_off = np.einsum("ij,ij->i", gap, sy.con_n)
    return z


def _contacts(sy: ShootingSystem, z_free: np.ndarray, tol: float) -> np.ndarray:
    """Add the wall contacts to a contact-free solution z_free (lambda = 0).

    Strategy 1: walls moved in while touching at the case's first-guess arc lengths, then the
    arc lengths freed (one re-seat at the closest point if that fails). Strategy 2: start where
    each wall would touch the contact-free shape and move the walls in with free arc lengths.
    """
    try:
        z = _march(sy, _seat(sy, z_free, sy.s_guess, "fixed"), _set_nu(sy), _PATH_TOL, 0.25)
        for _ in range(2):
            _final_modes(sy)
            if (out := _newton(sy, z, tol, max_iter=25)) is not None:
                return out[0]
            z = _seat(sy, z, _closest(sy, z), "fixed")
            sy.nu, out = 1.0, _newton(sy, z, _PATH_TOL)
            if out is None:
                break
            z = out[0]
    except ValueError:
        pass
    z = _seat(sy, z_free, _closest(sy, z_free), "free")
    sy.nu = 0.0
    out = _newton(sy, z, _PATH_TOL)
    if out is None:
        raise ValueError("continuum: no tangent point of the contact-free shape to start from")
    return _march(sy, out[0], _set_nu(sy), tol, 0.25)


def _solve_from_rest(sy: ShootingSystem, tol: float) -> np.ndarray:
    """Continuation from the unloaded rest shape (see the module docstring)."""
    out = _newton(sy, _initial(sy), tol)
    if out is None:
        raise ValueError("continuum: rest shape did not converge")
    k_ref = float(np.min(sy.beam.ei_Nmm2)) / sy.length**3  # N/mm, softer than any wire mode
    sy.pres_mode = "spring" if sy.nj else "off"

    def springs(t: float) -> None:
        sy.mu, sy.k = t, k_ref * (10.0 ** (_SPRING_DECADES * t) - 1.0)

    z = _march(sy, out[0], springs, tol if sy.nj + sy.nk == 0 else _PATH_TOL, 0.25)
    if sy.nj:
        sy.pres_rest, sy.pres_mode = sy.states(z)[sy.pres_node, :2].reshape(-1, 2), "on"
        z = _march(sy, z, _set_nu(sy), tol, 1.0)
        sy.pres_rest = sy.pres_xy  # from now on nu only moves the walls
    return _contacts(sy, z, tol) if sy.nk else z


def solve_continuum(case: dict, *, rtol: float = 1e-10, guess: dict | None = None) -> dict:
    """Solve a case (same dict as the FEM) to ~rtol relative; result keys as the FEM's.

    `guess` (an earlier result of either solver with "shape", "reactions", "contact_forces")
    only supplies starting values. Raises ValueError when the equations cannot be solved.
    "residual" is the max abs of the final dimensionless residuals (positions / L, angles in
    rad, moments / (EI_max / L)); "contact_forces"[k]["f_N"] is the signed multiplier lambda.
    """
    t0 = time.perf_counter()
    ode_rtol, tol = max(0.1 * rtol, 3e-14), max(rtol, 1e-13)
    sy, z = _build(case, ode_rtol), None
    if guess is not None and (zg := _from_guess(sy, case, guess)) is not None:
        _final_modes(sy)
        out = _newton(sy, zg, tol)
        if out is not None:
            z = out[0]
    if z is None:
        sy = _build(case, ode_rtol)
        z = _solve_from_rest(sy, tol)
    r, _ = sy.evaluate(z)
    if not (np.all(np.isfinite(z)) and np.max(np.abs(r)) <= tol):
        raise ValueError("continuum: final state does not satisfy the equations")
    s_c, xc = z[sy.i_s], sy.sweep(z)["xc"]
    extra = [float(q["s_mm"]) for k in ("loads", "prescribed") for q in case.get(k) or []]
    grid, s_extra = np.linspace(0.0, sy.length, 401), np.concatenate([extra, s_c])
    near = (np.any(np.abs(grid[:, None] - s_extra[None, :]) < 1e-9, axis=1) if len(s_extra)
            else False)
    grid = np.unique(np.concatenate([grid[~near], s_extra]))
    forces, lam = sy.node_forces(z)[0], z[sy.i_s - 1]
    total = forces.sum(axis=0) + lam @ sy.con_n
    reactions = [{"s_mm": float(p["s_mm"]), "fx_N": float(z[1 + 2 * j]),
                  "fy_N": float(z[2 + 2 * j]), "f_N": float(np.hypot(*z[1 + 2 * j:3 + 2 * j]))}
                 for j, p in enumerate(case.get("prescribed") or [])]
    contacts = [{"s_mm": float(s_c[k]), "x_mm": float(xc[k, 0]), "y_mm": float(xc[k, 1]),
                 "fx_N": float(lam[k] * sy.con_n[k, 0]), "fy_N": float(lam[k] * sy.con_n[k, 1]),
                 "f_N": float(lam[k])} for k in range(sy.nk)]
    return {"reactions": reactions, "contact_forces": contacts,
            "base_reaction": {"fx_N": float(-total[0]), "fy_N": float(-total[1]),
                              "m_Nmm": float(-z[0])},
            "shape": _shape(sy, z, grid).tolist(), "residual": float(np.max(np.abs(r))),
            "converged": True, "iterations": sy.iterations, "seconds": time.perf_counter() - t0}
