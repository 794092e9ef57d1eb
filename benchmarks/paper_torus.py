"""Noisy irregular tori of paper Sec. 3.2 (r = 1, R = 2.5; 820 and 220 points), shared by Figs. 8–9.

Two irregular triangulations, both with every vertex first placed exactly on
the torus:

- ``"jitter"``: the parametric grid of :func:`phantoms.meshes.torus` with
  every vertex moved by up to ``jitter`` grid cells in both parameters
  (uniform) — a regular connectivity with irregular triangles;
- ``"delaunay"``: area-uniform random points, triangulated by Delaunay in the
  periodic (φ·R, θ·r) parameter plane — irregular connectivity too.

Then each vertex is moved along the exact surface normal by uniform noise of
standard deviation σ_h (uniform on [−√3σ_h, √3σ_h]), the paper's "uniform
local height distribution". The moves keep φ and θ, so the analytic
curvature of :func:`phantoms.meshes.torus_curvature` at a noisy vertex is the
truth of the point it came from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from lesioncurv.curvature import curvatures
from phantoms import meshes

R_MAJOR = 2.5
R_MINOR = 1.0
#: Point counts of the paper's two tori and the parametric grids that give them.
GRIDS: dict[int, tuple[int, int]] = {820: (41, 20), 220: (22, 10)}
#: Tangential jitters (grid cells) of the "jitter" triangulation: mild and strong.
JITTERS = (0.1, 0.3)
#: Mean-curvature fields of the four methods (package defaults: tip normals,
#: weighting="paper", Eq. 10), the paper's first; then the triangular mean with
#: the package's other transfer weighting (docs/methods.md, "Weighting variants").
MEAN_METHODS: tuple[tuple[str, str], ...] = (
    ("H_triangular", "triangular"),
    ("H_laplace_beltrami", "Laplace-Beltrami"),
    ("H_concentrated", "concentrated"),
    ("H_barycentric", "barycentric"),
    ("H_triangular_area", "triangular, weighting=area"),
)


def mean_curvatures(vertices: np.ndarray, faces: np.ndarray) -> dict[str, np.ndarray]:
    """Return every :data:`MEAN_METHODS` field (H, 1/length) and ``vertex_area``, ``G_*``."""
    fields = dict(curvatures(vertices, faces, weighting="paper"))
    area = curvatures(vertices, faces, weighting="area", methods=["triangular"])
    fields["H_triangular_area"] = area["H_triangular"]
    return fields


@dataclass(frozen=True)
class NoisyTorus:
    """A noisy torus mesh and the analytic curvature of its vertices."""

    vertices: np.ndarray
    faces: np.ndarray
    truth: dict[str, np.ndarray]


def _torus_point(phi: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rho = R_MAJOR + R_MINOR * np.cos(theta)
    points = np.stack([rho * np.cos(phi), rho * np.sin(phi), R_MINOR * np.sin(theta)], axis=-1)
    normals = np.stack(
        [np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)], axis=-1
    )
    return points, normals


def delaunay_torus(n_points: int, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices, faces)``: a periodic Delaunay triangulation of random torus points.

    Points are area-uniform on the torus (rejection on θ with density
    ∝ R + r cos θ). The triangulation is made in the plane (φ·R, θ·r), tiled
    3 × 3 so it is periodic; a triangle is kept once, by its copy whose
    centroid lies in the central tile. Faces are oriented outwards.
    """
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0.0, 2.0 * np.pi, n_points)
    theta = np.empty(0)
    while theta.size < n_points:
        candidate = rng.uniform(0.0, 2.0 * np.pi, 4 * n_points)
        accept = rng.uniform(0.0, R_MAJOR + R_MINOR, candidate.size) < (
            R_MAJOR + R_MINOR * np.cos(candidate)
        )
        theta = np.concatenate([theta, candidate[accept]])
    theta = theta[:n_points]
    width, height = 2.0 * np.pi * R_MAJOR, 2.0 * np.pi * R_MINOR
    plane = np.stack([phi * R_MAJOR, theta * R_MINOR], axis=-1)
    shifts = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=float)
    tiled = (plane[None, :, :] + shifts[:, None, :] * (width, height)).reshape(-1, 2)
    triangles = Delaunay(tiled).simplices
    centroid = tiled[triangles].mean(axis=1)
    central = ((centroid[:, 0] >= 0) & (centroid[:, 0] < width) & (centroid[:, 1] >= 0)) & (
        centroid[:, 1] < height
    )
    faces = triangles[central] % n_points
    vertices, _ = _torus_point(phi, theta)
    # Orient outwards: the (φ, θ) plane's counter-clockwise order may map either way.
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    _, outward = _torus_point(
        np.arctan2(tri[..., 1], tri[..., 0]).mean(axis=1),
        np.arctan2(tri[..., 2], np.hypot(tri[..., 0], tri[..., 1]) - R_MAJOR).mean(axis=1),
    )
    flip = np.einsum("ij,ij->i", normal, outward) < 0
    faces[flip] = faces[flip][:, ::-1]
    return vertices, faces.astype(np.intp)


def noisy_torus(
    n_points: int,
    sigma_h: float,
    *,
    seed: int,
    triangulation: str = "jitter",
    jitter: float = 0.3,
) -> NoisyTorus:
    """Return a torus of ``n_points`` vertices, irregularly triangulated, with height noise σ_h.

    ``triangulation``: ``"jitter"`` (grid moved by up to ``jitter`` cells) or
    ``"delaunay"`` (``jitter`` unused). σ_h is in units of r (r = 1).
    """
    if triangulation == "jitter":
        n_major, n_minor = GRIDS[n_points]
        v, f = meshes.torus(n_major, n_minor, R=R_MAJOR, r=R_MINOR, jitter=jitter, seed=seed)
    elif triangulation == "delaunay":
        v, f = delaunay_torus(n_points, seed=seed)
    else:
        raise ValueError(f"unknown triangulation {triangulation!r}")
    truth = meshes.torus_curvature(v, R=R_MAJOR, r=R_MINOR)
    rng = np.random.default_rng(10_000 + seed)  # noise independent of the triangulation draw
    half_width = np.sqrt(3.0) * sigma_h
    v = v + rng.uniform(-half_width, half_width, len(v))[:, None] * truth["normal"]
    return NoisyTorus(vertices=v, faces=f, truth=truth)


def rmse_by_method(torus: NoisyTorus) -> dict[str, float]:
    """Return the RMSE of H of every mean method over the finite vertex values."""
    fields = mean_curvatures(torus.vertices, torus.faces)
    out = {}
    for key, _ in MEAN_METHODS:
        error = fields[key] - torus.truth["H"]
        finite = np.isfinite(error)
        out[key] = float(np.sqrt(np.mean(error[finite] ** 2))) if finite.any() else float("nan")
    return out
