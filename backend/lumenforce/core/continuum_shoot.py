"""Shooting equations of the continuum reference solver (driven by `continuum.py`).

Model (conventions): x' = (1 + N/EA) t + (V/kGA) nrm, theta' = kappa0 + m/EI, m' = -(x' x n)_z,
n piecewise constant (jumps by minus each point force). All multiple-shooting segments (or
pieces of them where a contact splits one) are integrated at once as one stacked ODE in the
normalised coordinate tau in [0, 1] (s = s_start + tau * h), together with the variational equations
needed for an exact Newton Jacobian. Per segment the state is 20 numbers:
X = (x_mm, y_mm, theta_rad, m_Nmm), dX/dtheta0, dX/dm0 (the x0/y0 columns are the identity)
and dX/dn for the (constant on the segment) internal force n = (nx_N, ny_N).
Segments never straddle a profile breakpoint, so EI(s) and kappa0(s) are linear on each.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

STATE = 20  # per-segment ODE size: 4 state + 8 (dX/dtheta0, dX/dm0) + 8 (dX/dn)


@dataclass(frozen=True)
class Beam:
    """Stiffness description: profiles over distance from tip (mm), compliances (1/N)."""

    length_mm: float
    ei_d_mm: np.ndarray  # ascending distances from the tip, shape (p,)
    ei_Nmm2: np.ndarray  # EI at those distances, shape (p,)
    k0_d_mm: np.ndarray
    k0_per_mm: np.ndarray
    c_axial: float  # 1/EA (0 = inextensible)
    c_shear: float  # 1/kGA (0 = no shear)

    def ei(self, s_mm: np.ndarray) -> np.ndarray:
        return np.interp(self.length_mm - np.asarray(s_mm), self.ei_d_mm, self.ei_Nmm2)

    def kappa0(self, s_mm: np.ndarray) -> np.ndarray:
        return np.interp(self.length_mm - np.asarray(s_mm), self.k0_d_mm, self.k0_per_mm)

    def breakpoints_mm(self) -> np.ndarray:
        """Arc lengths in (0, L) where a profile has a knot (kink or step)."""
        s = self.length_mm - np.concatenate([self.ei_d_mm, self.k0_d_mm])
        return np.unique(s[(s > 0.0) & (s < self.length_mm)])


def tangent_terms(theta, nx, ny, c_axial, c_shear):
    """Centre-line tangent x' = (1 + N/EA) t + (V/kGA) nrm and its partial derivatives.

    Returns (xp, yp, dxp_dth, dyp_dth, dxp_dnx, dxp_dny, dyp_dnx, dyp_dny); works on arrays.
    """
    c, s = np.cos(theta), np.sin(theta)
    axial = nx * c + ny * s
    shear = -nx * s + ny * c
    a = 1.0 + axial * c_axial
    b = shear * c_shear
    xp = a * c - b * s
    yp = a * s + b * c
    dxp_dth = shear * c_axial * c - a * s + axial * c_shear * s - b * c
    dyp_dth = shear * c_axial * s + a * c - axial * c_shear * c - b * s
    cross = c * s * (c_axial - c_shear)
    return (xp, yp, dxp_dth, dyp_dth, c * c * c_axial + s * s * c_shear, cross, cross,
            s * s * c_axial + c * c * c_shear)


def _seg_linear(beam: Beam, s0: np.ndarray, h: np.ndarray, fun) -> tuple[np.ndarray, np.ndarray]:
    """Value at tau=0 and slope in tau of a profile that is linear on each segment."""
    v1, v3 = fun(s0 + 0.25 * h), fun(s0 + 0.75 * h)
    slope = np.where(h > 0.0, 2.0 * (v3 - v1), 0.0)
    return v1 - 0.25 * slope, slope


class SegmentRHS:
    """Right-hand side of the stacked ODE, d/dtau of the (nseg, 20) state."""

    def __init__(self, beam: Beam, s0_mm: np.ndarray, h_mm: np.ndarray, n_seg: np.ndarray):
        self.beam, self.h, self.nx, self.ny = beam, h_mm, n_seg[:, 0], n_seg[:, 1]
        self.ei0, self.dei = _seg_linear(beam, s0_mm, h_mm, beam.ei)
        self.k00, self.dk0 = _seg_linear(beam, s0_mm, h_mm, beam.kappa0)

    def state_rate(self, tau: float, xs: np.ndarray):
        """d/ds of X plus the Jacobian entries; xs shape (nseg, 4)."""
        b = self.beam
        tt = tangent_terms(xs[:, 2], self.nx, self.ny, b.c_axial, b.c_shear)
        xp, yp, dxp_dth, dyp_dth, ax, ay, bx, by = tt
        inv_ei = 1.0 / (self.ei0 + self.dei * tau)
        thp = self.k00 + self.dk0 * tau + xs[:, 3] * inv_ei
        mp = -(xp * self.ny - yp * self.nx)
        f = np.stack([xp, yp, thp, mp], axis=1)
        dmp_dth = -(dxp_dth * self.ny - dyp_dth * self.nx)
        dmp_dnx = -ax * self.ny + bx * self.nx + yp
        dmp_dny = -ay * self.ny - xp + by * self.nx
        return f, (dxp_dth, dyp_dth, inv_ei, dmp_dth), (ax, ay, bx, by, dmp_dnx, dmp_dny)

    def __call__(self, tau: float, y: np.ndarray) -> np.ndarray:
        ys = y.reshape(-1, STATE)
        f, (a0, a1, a2, a3), (ax, ay, bx, by, mx, my) = self.state_rate(tau, ys[:, :4])
        out = np.empty_like(ys)
        out[:, :4] = f
        for k, col in enumerate((4, 8, 12, 16)):  # variation blocks (4 rows each)
            v = ys[:, col:col + 4]
            out[:, col] = a0 * v[:, 2]
            out[:, col + 1] = a1 * v[:, 2]
            out[:, col + 2] = a2 * v[:, 3]
            out[:, col + 3] = a3 * v[:, 2]
            if k >= 2:  # forcing of dX/dn by dF/dn
                bx_, by_, bm_ = (ax, bx, mx) if k == 2 else (ay, by, my)
                out[:, col] += bx_
                out[:, col + 1] += by_
                out[:, col + 3] += bm_
        out *= self.h[:, None]
        return out.ravel()


@dataclass
class SegmentFlow:
    """Integrated segments: end state, sensitivities and rates at both ends (per mm)."""

    x_end: np.ndarray  # (nseg, 4)
    d_dtheta0: np.ndarray  # (nseg, 4)
    d_dm0: np.ndarray  # (nseg, 4)
    d_dn: np.ndarray  # (nseg, 4, 2)
    rate_start: np.ndarray  # (nseg, 4) dX/ds at tau=0
    rate_end: np.ndarray  # (nseg, 4) dX/ds at tau=1
    sol: object | None = None  # dense output over tau (only when requested)


def integrate_segments(beam: Beam, s0_mm, h_mm, n_seg, x_start, *, rtol: float,
                       dense: bool = False) -> SegmentFlow:
    """Integrate every segment from its start state x_start (nseg, 4) over its length h_mm."""
    s0_mm, h_mm = np.asarray(s0_mm, float), np.asarray(h_mm, float)
    rhs = SegmentRHS(beam, s0_mm, h_mm, np.asarray(n_seg, float))
    nseg = len(h_mm)
    y0 = np.zeros((nseg, STATE))
    y0[:, :4] = x_start
    y0[:, 6] = 1.0  # d theta / d theta0
    y0[:, 11] = 1.0  # d m / d m0
    sol = solve_ivp(rhs, (0.0, 1.0), y0.ravel(), method="DOP853", rtol=rtol,
                    atol=rtol * 1e-3, dense_output=dense)
    if sol.status != 0:
        raise ValueError(f"continuum: segment integration failed: {sol.message}")
    ye = sol.y[:, -1].reshape(nseg, STATE)
    d_dn = np.stack([ye[:, 12:16], ye[:, 16:20]], axis=2)
    return SegmentFlow(ye[:, :4], ye[:, 4:8], ye[:, 8:12], d_dn,
                       rhs.state_rate(0.0, np.asarray(x_start, float))[0],
                       rhs.state_rate(1.0, ye[:, :4])[0], sol.sol if dense else None)


class ShootingSystem:
    """Scaled residual r(z) and exact Jacobian of the multiple-shooting equations.

    z = [m0, (Rx, Ry) per prescribed point, (lambda, s_c) per contact, (x, y, theta, m) per
    fixed node 1..nf] (node 0 is the base, node nf is the tip). A contact is not a node: the
    segment holding it is integrated in pieces split at its current arc length, so r(z) stays
    continuous when a contact slides past a node. Homotopy knobs: `mu` scales the loads, `k`
    (N/mm) is the stiffness of springs replacing the prescribed points in "spring" mode, `nu`
    moves the hard targets from `pres_rest` / walls from `con_off` to their final positions.
    """

    def __init__(self, beam: Beam, fixed_s, loads, pres_node, pres_xy, con_p, con_n, rtol):
        self.beam, self.length, self.rtol = beam, beam.length_mm, rtol
        self.nodes = np.concatenate([[0.0], fixed_s])
        self.loads, self.pres_node = loads, pres_node
        self.pres_xy, self.con_p, self.con_n = pres_xy, con_p, con_n
        self.nf, self.nj, self.nk = len(fixed_s), len(pres_node), len(con_p)
        self.ng = 1 + 2 * self.nj + 2 * self.nk
        self.nz = self.ng + 4 * self.nf
        self.m_ref = float(np.max(beam.ei_Nmm2)) / self.length
        self.f_ref = self.m_ref / self.length
        self.mu, self.k, self.nu, self.iterations = 0.0, 0.0, 1.0, 0
        self.pres_mode, self.con_mode = "off", ["off"] * self.nk  # con: off|fixed|free
        self.s_fix, self.con_off, self.pres_rest = np.zeros(self.nk), np.zeros(self.nk), pres_xy
        self.s_guess: np.ndarray = np.zeros(self.nk)  # first-guess contact s (set by the driver)
        lf = np.tile([self.f_ref, self.length], self.nk)
        self.z_scale = np.concatenate([[self.m_ref], np.full(2 * self.nj, self.f_ref), lf,
                                       np.tile([self.length, self.length, 1.0, self.m_ref],
                                               self.nf)])
        self.i_s = 2 + 2 * self.nj + 2 * np.arange(self.nk)  # contact arc-length entries of z

    def i_node(self, q: int) -> int:
        return self.ng + 4 * (q - 1)

    def states(self, z: np.ndarray) -> np.ndarray:
        """(nf + 1, 4) node states, base first."""
        return np.vstack([[0.0, 0.0, 0.0, z[0]], z[self.ng:].reshape(-1, 4)])

    def node_forces(self, z: np.ndarray):
        """Point force at each node (N), shape (nf + 1, 2), and d/d(global unknowns)."""
        f, df = np.zeros((self.nf + 1, 2)), np.zeros((self.nf + 1, 2, self.ng))
        for q, fl in self.loads:
            f[q] += self.mu * fl
        for j, q in enumerate(self.pres_node):
            f[q] += z[1 + 2 * j:3 + 2 * j]
            df[q, :, 1 + 2 * j:3 + 2 * j] += np.eye(2)
        return f, df

    def sweep(self, z: np.ndarray, dense: bool = False) -> dict:
        """Integrate all segments piece by piece; end and contact states with d/dz."""
        xs, s_c, lam, nf = self.states(z), z[self.i_s], z[self.i_s - 1], self.nf
        seg_of = np.clip(np.searchsorted(self.nodes, s_c, side="left") - 1, 0, nf - 1)
        per_seg: list[list[int]] = [[] for _ in range(nf)]
        for k in sorted(range(self.nk), key=lambda k: (s_c[k], k)):
            per_seg[seg_of[k]].append(k)
        rank = {k: r for lst in per_seg for r, k in enumerate(lst)}
        f, df = self.node_forces(z)
        suf, dsuf = np.cumsum(f[::-1], axis=0)[::-1], np.cumsum(df[::-1], axis=0)[::-1]
        x, d = xs[:-1].copy(), np.zeros((nf, 4, self.nz))
        d[0, 3, 0] = 1.0
        for i in range(1, nf):
            d[i, :, self.i_node(i):self.i_node(i) + 4] = np.eye(4)
        start, start_k = self.nodes[:-1].copy(), np.full(nf, -1)
        out: dict[str, Any] = {
            "xc": np.zeros((self.nk, 4)), "dc": np.zeros((self.nk, 4, self.nz)),
            "nb": np.zeros((self.nk, 2)), "dnb": np.zeros((self.nk, 2, self.ng)), "dense": []}
        for p in range(1 + max((len(lst) for lst in per_seg), default=0)):
            segs = np.array([i for i in range(nf) if len(per_seg[i]) >= p])
            end_k = np.array([per_seg[i][p] if p < len(per_seg[i]) else -1 for i in segs], int)
            end = self.nodes[segs + 1].copy()
            end[end_k >= 0] = s_c[end_k[end_k >= 0]]
            n, dn = suf[segs + 1].copy(), dsuf[segs + 1].copy()
            for k in range(self.nk):  # contacts downstream of each piece
                down = (seg_of[k] > segs) | ((seg_of[k] == segs) & (rank[k] >= p))
                n[down] += lam[k] * self.con_n[k]
                dn[down, :, self.i_s[k] - 1] += self.con_n[k]
            s0 = start[segs]
            flow = integrate_segments(self.beam, s0, end - s0, n, x[segs], rtol=self.rtol,
                                      dense=dense)
            phi = np.zeros((len(segs), 4, 4))
            phi[:, 0, 0] = phi[:, 1, 1] = 1.0
            phi[:, :, 2], phi[:, :, 3] = flow.d_dtheta0, flow.d_dm0
            dnew = np.einsum("sij,sjz->siz", phi, d[segs])
            dnew[:, :, :self.ng] += np.einsum("sij,sjz->siz", flow.d_dn, dn)
            for a, i in enumerate(segs):
                if start_k[i] >= 0:
                    dnew[a, :, self.i_s[start_k[i]]] -= phi[a] @ flow.rate_start[a]
                if end_k[a] >= 0:
                    k = end_k[a]
                    dnew[a, :, self.i_s[k]] += flow.rate_end[a]
                    out["xc"][k], out["dc"][k] = flow.x_end[a], dnew[a]
                    out["nb"][k], out["dnb"][k] = n[a], dn[a]
            x[segs], d[segs], start[segs], start_k[segs] = flow.x_end, dnew, end, end_k
            if dense:
                out["dense"].append((flow.sol, s0, end - s0))
        out["x"], out["d"] = x, d
        return out

    def dense_states(self, z: np.ndarray, grid: np.ndarray) -> np.ndarray:
        """(len(grid), 4) states (x, y, theta, m) at arc lengths grid (mm)."""
        res, done = np.zeros((len(grid), 4)), np.zeros(len(grid), bool)
        for sol, s0, h in self.sweep(z, dense=True)["dense"]:
            for a in range(len(s0)):
                pick = ~done & (grid >= s0[a]) & (grid <= s0[a] + h[a])
                if np.any(pick):
                    tau = (grid[pick] - s0[a]) / h[a] if h[a] > 0.0 else np.zeros(pick.sum())
                    res[pick] = sol(tau)[STATE * a:STATE * a + 4].T
                    done |= pick
        return res

    def evaluate(self, z: np.ndarray):
        """Scaled residual (nz,) and scaled Jacobian (nz, nz)."""
        sw, xs = self.sweep(z), self.states(z)
        r, jac = np.zeros(self.nz), np.zeros((self.nz, self.nz))
        for i in range(self.nf):
            r[4 * i:4 * i + 4], jac[4 * i:4 * i + 4] = sw["x"][i] - xs[i + 1], sw["d"][i]
            jac[4 * i:4 * i + 4, self.i_node(i + 1):self.i_node(i + 1) + 4] -= np.eye(4)
        scale: list[np.ndarray | list[float]]
        row, scale = 4 * self.nf, [np.tile([self.length, self.length, 1.0, self.m_ref], self.nf)]
        r[row], jac[row, self.i_node(self.nf) + 3] = xs[self.nf, 3], 1.0  # m(L) = 0
        scale.append([self.m_ref])
        for j, q in enumerate(self.pres_node):
            ra, ir, iq = row + 1 + 2 * j, 1 + 2 * j, self.i_node(q)
            rows, target = slice(ra, ra + 2), self.pres_xy[j] + (1.0 - self.nu) * (
                self.pres_rest[j] - self.pres_xy[j])
            if self.pres_mode == "on":
                r[rows], jac[rows, iq:iq + 2] = xs[q, :2] - target, np.eye(2)
            else:
                r[rows], jac[rows, ir:ir + 2] = z[ir:ir + 2], np.eye(2)
                if self.pres_mode == "spring":
                    r[rows] -= self.k * (self.pres_xy[j] - xs[q, :2])
                    jac[rows, iq:iq + 2] = self.k * np.eye(2)
            scale.append([self.length if self.pres_mode == "on" else self.f_ref] * 2)
        row += 1 + 2 * self.nj
        for k, mode in enumerate(self.con_mode):
            il, nk, ra, dc = self.i_s[k] - 1, self.con_n[k], row + 2 * k, sw["dc"][k]
            if mode == "off":
                r[ra], jac[ra, il] = z[il], 1.0
            else:
                r[ra] = nk @ (sw["xc"][k, :2] - self.con_p[k]) - (1.0 - self.nu) * self.con_off[k]
                jac[ra] = nk @ dc[:2]
            scale.append([self.f_ref if mode == "off" else self.length,
                          1.0 if mode == "free" else self.length])
            if mode != "free":
                r[ra + 1], jac[ra + 1, il + 1] = z[il + 1] - self.s_fix[k], 1.0
                continue
            navg = sw["nb"][k] - 0.5 * z[il] * nk  # mean of the one-sided internal forces
            dnavg = sw["dnb"][k].copy()
            dnavg[:, il] -= 0.5 * nk
            xp, yp, dxt, dyt, ax, ay, bx, by = tangent_terms(
                sw["xc"][k, 2], navg[0], navg[1], self.beam.c_axial, self.beam.c_shear)
            r[ra + 1], jac[ra + 1] = nk[0] * xp + nk[1] * yp, (nk[0] * dxt + nk[1] * dyt) * dc[2]
            jac[ra + 1, :self.ng] += np.array([nk @ [ax, bx], nk @ [ay, by]]) @ dnavg
        rs = np.concatenate(scale)
        return r / rs, jac / rs[:, None] * self.z_scale[None, :]
