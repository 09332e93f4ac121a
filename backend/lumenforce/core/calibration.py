"""Image calibration: pixels (x right, y down) -> phantom plane mm (x right, y down).

:class:`Calibration`: optional lens undistortion (OpenCV pinhole model), then a plane homography
from undistorted px to mm; :func:`calibrate_checkerboard` estimates one. Pure: arrays in/out."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lumenforce.core import limits
from lumenforce.errors import LumenForceError

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
_DIST_LENGTHS = (4, 5, 8, 12, 14)


class CalibrationError(LumenForceError, ValueError):
    """Invalid calibration input or parameters; the message names the cause."""


class BoardNotFoundError(CalibrationError):
    """No checkerboard found in some images; ``indices`` are their 0-based positions."""

    def __init__(self, indices: list[int], message: str) -> None:
        self.indices = list(indices)
        super().__init__(message)


def _array(name: str, value, shape: tuple[int | None, ...] = (None, 2)) -> np.ndarray:
    """Float copy of value, checked finite with the given shape (None: any length)."""
    a = np.array(value, dtype=float)
    fits = a.ndim == len(shape) and all(n in (None, m)
                                        for n, m in zip(shape, a.shape, strict=True))
    if not fits or not np.all(np.isfinite(a)):
        want = str(shape).replace("None", "n")
        raise CalibrationError(f"{name}: expected a finite {want} array, got shape {a.shape}")
    return a


def _apply_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    w = h[2, 0] * pts[:, 0] + h[2, 1] * pts[:, 1] + h[2, 2]
    x = (h[0, 0] * pts[:, 0] + h[0, 1] * pts[:, 1] + h[0, 2]) / w
    y = (h[1, 0] * pts[:, 0] + h[1, 1] * pts[:, 1] + h[1, 2]) / w
    return np.column_stack([x, y])


def _jac_h(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(n, 2, 2) Jacobian d(H p)/dp of the homography at points pts."""
    w = h[2, 0] * pts[:, 0] + h[2, 1] * pts[:, 1] + h[2, 2]
    m = _apply_h(h, pts)
    return (h[None, :2, :2] - m[:, :, None] * h[None, 2, :2][:, None, :]) / w[:, None, None]


def _lens_forward(k: np.ndarray, d: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted px (n, 2) -> raw px (n, 2) and d(raw px)/d(normalised x, y) (n, 2, 2)."""
    n = _apply_h(np.linalg.inv(k), u)
    obj = np.column_stack([n, np.ones(len(n))])
    px, jp = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, d)
    return px.reshape(-1, 2), jp[:, 3:5].reshape(-1, 2, 2)  # d/d(tvec x, y) = d/d(x, y) at z=1


@dataclass(frozen=True, eq=False)
class Calibration:
    """Pixel -> mm mapping. homography: 3x3, undistorted px -> mm (normalised to h[2,2] = 1).

    camera_matrix (3x3) and dist_coeffs (4, 5, 8, 12 or 14) come together or not at all;
    image_size is (width, height) in px when known (used by ``mm_per_px_nominal``).
    """

    homography: np.ndarray
    camera_matrix: np.ndarray | None = None
    dist_coeffs: np.ndarray | None = None
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        h = _array("homography", self.homography, (3, 3))
        if np.linalg.cond(h) > 1e15:
            raise CalibrationError("homography: singular matrix, cannot map pixels to mm")
        with np.errstate(all="ignore"):  # a wild matrix overflows: refused below, not warned
            normalised = h / h[2, 2] if h[2, 2] else h
        if not np.all(np.isfinite(normalised)):
            raise CalibrationError("homography: its entries overflow when normalised to "
                                   "h[2][2] = 1; not a camera-to-plane mapping")
        object.__setattr__(self, "homography", normalised)
        if (self.camera_matrix is None) != (self.dist_coeffs is None):
            raise CalibrationError("camera_matrix and dist_coeffs must be given together")
        if self.camera_matrix is not None:
            k = _array("camera_matrix", self.camera_matrix, (3, 3))
            if k[0, 0] <= 0 or k[1, 1] <= 0 or k[1, 0] != 0 or np.any(k[2] != (0, 0, 1)):
                raise CalibrationError("camera_matrix: expected [[fx, s, cx], [0, fy, cy], "
                                       "[0, 0, 1]] with fx, fy > 0")
            d = np.array(self.dist_coeffs, dtype=float).ravel()
            if d.size not in _DIST_LENGTHS or not np.all(np.isfinite(d)):
                raise CalibrationError(f"dist_coeffs: expected {_DIST_LENGTHS} finite values, "
                                       f"got {d.size}")
            object.__setattr__(self, "camera_matrix", k)
            object.__setattr__(self, "dist_coeffs", d)
        if self.image_size is not None:
            size = tuple(int(v) for v in self.image_size)
            if len(size) != 2 or min(size) <= 0:
                raise CalibrationError(f"image_size: expected positive (width, height), "
                                       f"got {self.image_size}")
            object.__setattr__(self, "image_size", size)
        with np.errstate(all="ignore"):
            scale = self.mm_per_px_nominal
        if not (np.isfinite(scale) and limits.MM_PER_PX.contains(scale)):
            raise CalibrationError(f"homography: its scale is {scale:.3g} mm/px, outside "
                                   f"{limits.MM_PER_PX.describe()}")
        for a in (self.homography, self.camera_matrix, self.dist_coeffs):
            if a is not None:
                a.setflags(write=False)

    @classmethod
    def from_scale(cls, mm_per_px: float) -> Calibration:
        """Uniform scale: x_mm = x_px * mm_per_px, y_mm = y_px * mm_per_px (exactly)."""
        s = float(mm_per_px)
        if not np.isfinite(s) or s <= 0:
            raise CalibrationError(f"mm_per_px: must be a finite number > 0, got {mm_per_px!r}")
        return cls(np.diag([s, s, 1.0]))

    @classmethod
    def from_homography(cls, h, image_size: tuple[int, int] | None = None) -> Calibration:
        """Plane homography (3x3, px -> mm), no lens distortion."""
        return cls(np.asarray(h, dtype=float), image_size=image_size)

    @property
    def has_distortion(self) -> bool:
        """True when intrinsics with non-zero distortion coefficients are present."""
        return self.dist_coeffs is not None and bool(np.any(self.dist_coeffs != 0))

    def undistort_points(self, points_px) -> np.ndarray:
        """(n, 2) raw px -> (n, 2) undistorted px (same camera matrix); identity without lens."""
        p = _array("points_px", points_px)
        if self.camera_matrix is None or len(p) == 0:
            return p.copy()
        u = cv2.undistortPoints(p.reshape(-1, 1, 2), self.camera_matrix, self.dist_coeffs,
                                P=self.camera_matrix, criteria=_UNDISTORT_CRITERIA)
        return u.reshape(-1, 2).astype(float)

    def points_to_mm(self, points_px) -> np.ndarray:
        """(n, 2) image px -> (n, 2) phantom-plane mm."""
        return _apply_h(self.homography, self.undistort_points(points_px))

    def points_to_px(self, points_mm) -> np.ndarray:
        """(n, 2) phantom-plane mm -> (n, 2) raw image px (inverse of ``points_to_mm``)."""
        u = _apply_h(np.linalg.inv(self.homography), _array("points_mm", points_mm))
        if self.camera_matrix is None or self.dist_coeffs is None or len(u) == 0:
            return u
        return _lens_forward(self.camera_matrix, self.dist_coeffs, u)[0]

    def jacobian_at(self, points_px) -> np.ndarray:
        """(n, 2, 2) local Jacobian d(mm)/d(px) of ``points_to_mm`` (mm/px)."""
        p = _array("points_px", points_px)
        u = self.undistort_points(p)
        jac = _jac_h(self.homography, u)
        if self.camera_matrix is None or self.dist_coeffs is None or len(p) == 0:
            return jac
        k = self.camera_matrix
        jf = _lens_forward(k, self.dist_coeffs, u)[1]  # d(raw px)/d(normalised), chain rule:
        return jac @ k[None, :2, :2] @ np.linalg.inv(jf)  # d(mm)/d(u) d(u)/d(n) d(n)/d(raw)

    def vectors_to_mm(self, points_px, vectors) -> np.ndarray:
        """Directions at points (n, 2 px) mapped to the mm plane, unit length (n, 2)."""
        v = _array("vectors", vectors)
        p = _array("points_px", points_px)
        if v.shape != p.shape:
            raise CalibrationError(f"vectors: shape {v.shape} does not match points {p.shape}")
        if np.any(np.hypot(v[:, 0], v[:, 1]) == 0):
            raise CalibrationError("vectors: zero-length direction cannot be mapped")
        out = np.einsum("nij,nj->ni", self.jacobian_at(p), v)
        return out / np.hypot(out[:, 0], out[:, 1])[:, None]

    def lengths_scale_at(self, points_px) -> np.ndarray:
        """(n,) local isotropic scale at the points (mm/px): sqrt(|det J|)."""
        return np.sqrt(np.abs(np.linalg.det(self.jacobian_at(points_px))))

    @property
    def mm_per_px_nominal(self) -> float:
        """Mean scale (mm/px), for converting px tolerances: over a 5x5 grid of the image when
        its size is known, else at the principal point, else at pixel (0, 0)."""
        if self.image_size is not None:
            w, h = self.image_size
            gx, gy = np.meshgrid(np.linspace(0, w - 1, 5), np.linspace(0, h - 1, 5))
            pts = np.column_stack([gx.ravel(), gy.ravel()])
        elif self.camera_matrix is not None:
            pts = self.camera_matrix[None, :2, 2]
        else:
            pts = np.zeros((1, 2))
        return float(np.mean(self.lengths_scale_at(pts)))

    def undistort_image(self, img: np.ndarray) -> np.ndarray:
        """Image with lens distortion removed (same camera matrix); a copy without intrinsics."""
        img = np.asarray(img)
        if self.camera_matrix is None:
            return img.copy()
        size = (img.shape[1], img.shape[0])
        if self.image_size is not None and size != self.image_size:
            raise CalibrationError(f"image size {size} differs from the calibrated "
                                   f"{self.image_size} (width, height)")
        return cv2.undistort(img, self.camera_matrix, self.dist_coeffs,
                             newCameraMatrix=self.camera_matrix)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Outcome of :func:`calibrate_checkerboard`. rms_px: reprojection RMS (px) of the camera
    calibration over all views, or of image 0's homography (fallback); per_view_rms_px: per view;
    plane_rms_mm: RMS (mm) of points_to_mm on image 0's corners against the board."""

    calibration: Calibration
    rms_px: float
    per_view_rms_px: tuple[float, ...]
    plane_rms_mm: float
    board: tuple[int, int]
    square_mm: float
    image_size: tuple[int, int]
    notes: tuple[str, ...] = ()


def board_points_mm(board: tuple[int, int], square_mm: float) -> np.ndarray:
    """(nx*ny, 2) inner corners (mm) in OpenCV order: origin at the first, x along rows."""
    nx, ny = board
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny))
    return np.column_stack([gx.ravel(), gy.ravel()]).astype(float) * float(square_mm)


def _gray(img, index: int) -> np.ndarray:
    a = np.asarray(img)
    if a.dtype != np.uint8 or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise CalibrationError(f"image {index}: expected an 8-bit gray, BGR or BGRA image, got "
                               f"dtype {a.dtype}, shape {a.shape}")
    if a.ndim == 2:
        return a
    return cv2.cvtColor(a, cv2.COLOR_BGRA2GRAY if a.shape[2] == 4 else cv2.COLOR_BGR2GRAY)


def _find_corners(gray: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board, flags=flags)
    if not found:
        return None
    c = corners.reshape(board[1], board[0], 2)
    spacing = min(np.linalg.norm(np.diff(c, axis=a), axis=2).min() for a in (0, 1))
    win = int(np.clip(spacing * 0.4, 2, 11))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (win, win), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(float)


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def calibrate_checkerboard(images: list[np.ndarray], board: tuple[int, int] = (9, 6),
                           square_mm: float = 10.0) -> CalibrationResult:
    """Calibrate from checkerboard views (8-bit gray or BGR, all the same size).

    board: inner corners (per row, per column); square_mm: square side (mm). >= 3 views: lens
    intrinsics and distortion (cv2.calibrateCamera); 1-2 views: homography only. The board in
    the FIRST image defines the phantom plane (origin at its first corner, x along its rows).
    """
    nx, ny = (int(v) for v in board)
    if nx < 2 or ny < 2:
        raise CalibrationError(f"board: need >= 2 inner corners each way, got {board}")
    if not np.isfinite(square_mm) or square_mm <= 0:
        raise CalibrationError(f"square_mm: must be a finite number > 0, got {square_mm!r}")
    if len(images) < 1:
        raise CalibrationError("no images: need >= 1 checkerboard view (>= 3 for distortion)")
    grays = [_gray(img, i) for i, img in enumerate(images)]
    w, h = grays[0].shape[1], grays[0].shape[0]
    odd = [i for i, g in enumerate(grays) if g.shape != grays[0].shape]
    if odd:
        raise CalibrationError(f"image {odd[0]}: size {grays[odd[0]].shape[1]}x"
                               f"{grays[odd[0]].shape[0]} differs from image 0 ({w}x{h})")
    found = [_find_corners(g, (nx, ny)) for g in grays]
    missing = [i for i, c in enumerate(found) if c is None]
    if missing:
        raise BoardNotFoundError(missing, f"checkerboard with {nx}x{ny} inner corners not "
                                 f"found in image(s) {', '.join(map(str, missing))}")
    corners = [c for c in found if c is not None]
    board_mm = board_points_mm((nx, ny), square_mm)
    k, d, notes = None, None, []
    if len(corners) >= 3:
        obj = np.column_stack([board_mm, np.zeros(len(board_mm))]).astype(np.float32)
        rms, k_cv, d_cv, _, _, _, _, per_view = cv2.calibrateCameraExtended(
            [obj] * len(corners), [c.astype(np.float32) for c in corners], (w, h),
            np.eye(3), np.zeros(5))
        k, d = np.asarray(k_cv, dtype=float), np.ravel(d_cv).astype(float)
        first = Calibration(np.eye(3), k, d).undistort_points(corners[0])
    else:
        first = corners[0]
        notes.append(f"{len(grays)} view(s): fewer than 3, so no lens intrinsics or distortion "
                     "were estimated; plane homography of image 0 only"
                     + ("; image 1 was not used" if len(grays) == 2 else ""))
    hom, _ = cv2.findHomography(first, board_mm, 0)
    if hom is not None and np.linalg.det(_jac_h(hom, first[:1])[0]) < 0:
        board_mm = board_mm * (1.0, -1.0)  # mirrored frame: keep x right, y down
        hom, _ = cv2.findHomography(first, board_mm, 0)
        notes.append("board y axis reversed to keep the mm frame x right, y down")
    if hom is None:
        raise CalibrationError("image 0: homography of the board corners could not be fitted")
    cal = Calibration(hom, k, d, (w, h))
    if k is None:
        rms = _rms(_apply_h(np.linalg.inv(cal.homography), board_mm), first)
        per_view = np.array([rms])
    return CalibrationResult(cal, float(rms), tuple(float(e) for e in np.ravel(per_view)),
                             _rms(cal.points_to_mm(corners[0]), board_mm), (nx, ny),
                             float(square_mm), (w, h), tuple(notes))
