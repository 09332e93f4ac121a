"""The discretised wire: nodes at arc lengths, rest geometry, and per-element stiffness."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .profile import ArcProfile, bending_flexibility, split_at


def bowing(t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """Relative arc length a cubic element adds over its chord when its end tangents are
    t1, t2 (rad) off the chord: (2 t1^2 - t1 t2 + 2 t2^2) / 30 (the shallow-arch term)."""
    return (2 * t1 * t1 - t1 * t2 + 2 * t2 * t2) / 30.0


@dataclass(frozen=True)
class BeamModel:
    """A planar beam mesh, base node 0 clamped at the origin with its tangent along +x.

    Arrays per node (n,): s_mm, rest angle; (n, 2): rest positions. Per element (e,): rest arc
    length, rest chord length and angle, rest local end rotations, EA, EI, shear parameter Phi.
    """

    length_mm: float
    s_mm: np.ndarray
    rest_xy_mm: np.ndarray
    rest_angle_rad: np.ndarray
    arc0_mm: np.ndarray
    chord0_mm: np.ndarray
    beta0_rad: np.ndarray
    theta0_rad: np.ndarray  # (e, 2) rest end rotations relative to the chord
    arc_rest_mm: np.ndarray  # rest chord times the bowing factor: zero axial strain
    ea_N: np.ndarray
    ei_Nmm2: np.ndarray  # per element, an equivalent uniform EI (for reporting)
    bending_stiffness: np.ndarray  # (e, 3) [k11, k12, k22]: end moments from end rotations
    curvature: ArcProfile

    @property
    def n_nodes(self) -> int:
        return len(self.s_mm)

    @property
    def n_elements(self) -> int:
        return len(self.s_mm) - 1

    def node_index(self, s_mm: float) -> int:
        """Index of the node placed exactly at s_mm (mesh nodes are put at every required s)."""
        i = int(np.searchsorted(self.s_mm, s_mm))
        i = min(max(i, 0), self.n_nodes - 1)
        if abs(self.s_mm[i] - s_mm) > 1e-9 * self.length_mm:
            i = i - 1 if i > 0 and abs(self.s_mm[i - 1] - s_mm) < abs(self.s_mm[i] - s_mm) else i
        return i

    def rest_angle(self, s_mm: np.ndarray) -> np.ndarray:
        return self.curvature.integral(s_mm)


SOFT_NODE_GAP = 0.1  # a soft node closer than this (in elements) to another is dropped


def node_positions(length_mm: float, elements: int, required_s_mm: np.ndarray,
                   soft_s_mm: np.ndarray | None = None) -> np.ndarray:
    """Node arc lengths: about `elements` equal elements, with a node exactly at each required
    s, and at each soft s (contacts) unless that would make an element shorter than
    SOFT_NODE_GAP of the nominal size."""
    h = length_mm / elements
    anchors = [0.0, float(length_mm), *np.asarray(required_s_mm, float).tolist()]
    if soft_s_mm is not None and len(soft_s_mm):
        gap = SOFT_NODE_GAP * h
        for s in sorted(np.asarray(soft_s_mm, float).tolist()):
            if min(abs(a - s) for a in anchors) >= gap:
                anchors.append(s)
    if len(anchors) == 2:
        return np.linspace(0.0, length_mm, elements + 1)
    knots = np.unique(np.array(anchors))
    counts = np.maximum(1, np.round(np.diff(knots) / h).astype(int))
    # each span split into equal parts: the node index k within span j sits at fraction k/n_j
    span = np.repeat(np.arange(len(counts)), counts)
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    nodes = knots[span] + (knots[span + 1] - knots[span]) * within / counts[span]
    return np.append(nodes, length_mm)


def build_model(
    length_mm: float,
    s_nodes_mm: np.ndarray,
    ei: ArcProfile,
    curvature: ArcProfile,
    ea_N: float,
    kga_N: float | None,
) -> BeamModel:
    """Rest geometry from the intrinsic curvature and element properties from the profiles."""
    s = np.asarray(s_nodes_mm, dtype=float)
    s1, s2 = s[:-1], s[1:]
    arc0 = s2 - s1
    if curvature.is_zero:
        angle = np.zeros_like(s)
        chords = np.column_stack([arc0, np.zeros_like(arc0)])
    else:
        # Simpson's rule on the unit tangent (the angle is at most quadratic in s on an
        # element), on each side of a step of the curvature inside one
        angle = curvature.integral(s)
        start, end, owner = split_at(curvature.steps_mm, s1, s2)
        a0, a1, mid = np.split(curvature.integral(np.concatenate(
            [start, end, 0.5 * (start + end)])), 3)
        sixth = (end - start) / 6.0
        chords = np.zeros((len(arc0), 2))
        np.add.at(chords, owner, np.column_stack([
            sixth * (np.cos(a0) + 4.0 * np.cos(mid) + np.cos(a1)),
            sixth * (np.sin(a0) + 4.0 * np.sin(mid) + np.sin(a1))]))
    rest_xy = np.vstack([[0.0, 0.0], np.cumsum(chords, axis=0)])
    chord0 = np.hypot(chords[:, 0], chords[:, 1])
    beta0 = np.arctan2(chords[:, 1], chords[:, 0])
    theta0 = np.stack([angle[:-1] - beta0, angle[1:] - beta0], axis=1)
    flex = bending_flexibility(ei, s1, s2)
    # EI of a uniform element with the same antisymmetric-bending compliance
    ei_e = arc0 / (3.0 * (flex[:, 0] + 2.0 * flex[:, 1] + flex[:, 2]))
    if kga_N is not None:  # shear: both end rotations gain V / kGA, V = (M1 + M2) / h
        flex += (1.0 / (kga_N * arc0))[:, None]
    det = flex[:, 0] * flex[:, 2] - flex[:, 1] ** 2
    stiffness = np.column_stack([flex[:, 2] / det, -flex[:, 1] / det, flex[:, 0] / det])
    return BeamModel(
        length_mm=float(length_mm),
        s_mm=s,
        rest_xy_mm=rest_xy,
        rest_angle_rad=angle,
        arc0_mm=arc0,
        chord0_mm=chord0,
        beta0_rad=beta0,
        theta0_rad=theta0,
        arc_rest_mm=chord0 * (1.0 + bowing(theta0[:, 0], theta0[:, 1])),
        ea_N=np.full_like(arc0, ea_N),
        ei_Nmm2=ei_e,
        bending_stiffness=stiffness,
        curvature=curvature,
    )
