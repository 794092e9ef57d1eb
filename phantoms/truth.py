"""Ground-truth curvature of an analytic shape at the nearest surface point of query points.

Query points (typically mesh vertices, world mm) are projected onto the shape's
surface ``F = 0`` — in closed form for the sphere, torus and ellipsoid, by a
vectorised Newton iteration on the closest-point conditions otherwise — and the
curvature of the level set is computed there from the exact gradient and
Hessian of ``F`` (Goldman 2005). Signs follow docs/methods.md ("Conventions"):
outward normals (``F < 0`` inside), a sphere of radius R has H = +1/R,
G = +1/R², k1 ≥ k2.
"""

from __future__ import annotations

import numpy as np

from phantoms.shapes import Shape

__all__ = ["closest_points", "ground_truth", "level_set_curvature"]


def level_set_curvature(gradient: np.ndarray, hessian: np.ndarray) -> dict[str, np.ndarray]:
    """Return H, G, k1, k2 and frames of the level sets of F from its derivatives.

    Parameters
    ----------
    gradient : (n, 3) array
        ``grad F`` at the points (non-zero).
    hessian : (n, 3, 3) array
        Hessian of ``F`` at the points.

    Returns
    -------
    dict
        ``H``, ``G``, ``k1``, ``k2`` (n,), in 1/mm and 1/mm², the package's signs for
        ``F < 0`` inside; ``normal`` (outward unit normal), ``d1``, ``d2``
        (unit principal directions of k1 and k2), each (n, 3).

    Notes
    -----
    The shape operator is ``P·Hess F·P/|grad F|`` with ``P = I - n nᵀ``,
    restricted to the tangent plane; on a sphere ``F = |x| - R`` it is ``I/R``,
    positive as the package's convention requires. Its trace/2 and determinant equal
    Goldman's mean and Gaussian curvature formulas (with the mean sign flipped
    to the outward convention).
    """
    g = np.asarray(gradient, dtype=np.float64)
    hess = np.asarray(hessian, dtype=np.float64)
    norm = np.linalg.norm(g, axis=1)
    normal = g / norm[:, None]
    # Any tangent basis works; cross with the axis least aligned with n.
    helper = np.eye(3)[np.argmin(np.abs(normal), axis=1)]
    t1 = np.cross(normal, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normal, t1)
    s11 = np.einsum("ni,nij,nj->n", t1, hess, t1) / norm
    s22 = np.einsum("ni,nij,nj->n", t2, hess, t2) / norm
    s12 = np.einsum("ni,nij,nj->n", t1, hess, t2) / norm
    mean = 0.5 * (s11 + s22)
    gauss = s11 * s22 - s12 * s12
    half_gap = np.hypot(0.5 * (s11 - s22), s12)
    angle = 0.5 * np.arctan2(2.0 * s12, s11 - s22)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return {
        "H": mean,
        "G": gauss,
        "k1": mean + half_gap,
        "k2": mean - half_gap,
        "normal": normal,
        "d1": c * t1 + s * t2,
        "d2": -s * t1 + c * t2,
    }


def _project_along_gradient(
    shape: Shape, points: np.ndarray, *, iterations: int = 60, tol: float = 1e-13
) -> np.ndarray:
    """Return surface points reached by Newton steps along grad F from each point."""
    foot = points.copy()
    active = np.arange(len(points))
    for _ in range(iterations):
        if active.size == 0:
            break
        values, grad, _ = shape.derivatives(foot[active], order=1)
        g2 = np.einsum("ni,ni->n", grad, grad)
        step = (values / np.maximum(g2, 1e-300))[:, None] * grad
        # |grad F| <= 1 means the distance is at least |F|; limit overshoot
        # where the field is compressed (thin tips) to a few times that.
        length = np.linalg.norm(step, axis=1)
        limit = 4.0 * np.abs(values) + 1e-3
        step *= np.minimum(1.0, limit / np.maximum(length, 1e-300))[:, None]
        foot[active] -= step
        done = np.abs(values) <= tol * (1.0 + np.abs(foot[active]).max(axis=1))
        active = active[~done]
    return foot


def closest_points(
    shape: Shape, points: np.ndarray, *, iterations: int = 50
) -> tuple[np.ndarray, np.ndarray]:
    """Return the nearest surface points of ``shape`` to world points, and a success flag.

    Parameters
    ----------
    shape : Shape
        Analytic shape.
    points : (n, 3) array
        Query points in world mm.
    iterations : int
        Maximum Newton iterations of the generic projection.

    Returns
    -------
    foot : (n, 3) array
        Closest surface points (world mm).
    converged : (n,) bool array
        True where the closest-point conditions ``F(y) = 0`` and
        ``x - y ∥ grad F(y)`` hold to ~1e-10 mm. Closed forms always succeed.

    Notes
    -----
    Without a closed form, each point is first pushed onto ``F = 0`` along the
    gradient, then slid along the surface while that brings it closer, then
    refined by Newton's method on the Lagrange conditions
    ``y - x + λ grad F(y) = 0, F(y) = 0`` (a batched 4×4 solve per step). A
    refinement that ends farther away (another critical point of the
    distance) is rejected and flagged. The result is a local minimum of the
    distance; for points within a voxel of a surface whose curvature radius
    exceeds that distance it is the global one.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    exact = shape.closest_points(points)
    if exact is not None:
        good = np.all(np.isfinite(exact), axis=1)
        if np.all(good):
            return exact, np.ones(len(points), dtype=bool)
        foot, converged = closest_points_newton(shape, points[~good], iterations=iterations)
        exact[~good] = foot
        ok = np.ones(len(points), dtype=bool)
        ok[~good] = converged
        return exact, ok
    return closest_points_newton(shape, points, iterations=iterations)


def _descend_along_surface(
    shape: Shape, points: np.ndarray, foot: np.ndarray, *, iterations: int = 40
) -> np.ndarray:
    """Return surface points that locally minimise the distance to ``points``.

    From a surface point y, step along the tangential part of ``x - y`` and
    project back onto ``F = 0``; a step that does not bring the point closer
    is halved. Every accepted step decreases the distance, so this ends near a
    local minimum (not a saddle or a maximum, where Newton's method alone may
    go), where Newton then converges quadratically.
    """
    foot = foot.copy()
    step = np.ones(len(points))
    active = np.arange(len(points))
    scale = 1.0 + np.abs(points).max(axis=1)
    for _ in range(iterations):
        if active.size == 0:
            break
        x, y = points[active], foot[active]
        _, grad, _ = shape.derivatives(y, order=1)
        normal = grad / np.linalg.norm(grad, axis=1, keepdims=True)
        offset = x - y
        tangent = offset - np.einsum("ni,ni->n", offset, normal)[:, None] * normal
        candidate = _project_along_gradient(
            shape, y + step[active, None] * tangent, iterations=12, tol=1e-12
        )
        closer = np.linalg.norm(x - candidate, axis=1) < np.linalg.norm(offset, axis=1)
        foot[active[closer]] = candidate[closer]
        step[active[~closer]] *= 0.5
        still = (np.linalg.norm(tangent, axis=1) > 1e-7 * scale[active]) & (step[active] > 1e-4)
        active = active[still]
    return foot


def closest_points_newton(
    shape: Shape, points: np.ndarray, *, iterations: int = 50
) -> tuple[np.ndarray, np.ndarray]:
    """Return nearest surface points by the generic projection, and a success flag.

    Gradient-flow projection onto ``F = 0``, a descent along the surface to a
    local minimum of the distance, then Newton's method on the Lagrange
    conditions (step length limited to 0.25 mm per iteration).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    start = _descend_along_surface(shape, points, _project_along_gradient(shape, points))
    foot = start.copy()
    _, grad, _ = shape.derivatives(foot, order=1)
    lam = np.einsum("ni,ni->n", points - foot, grad) / np.einsum("ni,ni->n", grad, grad)
    converged = np.zeros(len(points), dtype=bool)
    active = np.arange(len(points))
    scale = 1.0 + np.abs(points).max(axis=1)
    for _ in range(iterations):
        if active.size == 0:
            break
        y, x, la = foot[active], points[active], lam[active]
        values, g, hess = shape.derivatives(y)
        assert hess is not None
        system = np.zeros((len(active), 4, 4))
        system[:, :3, :3] = np.eye(3) + la[:, None, None] * hess
        system[:, :3, 3] = g
        system[:, 3, :3] = g
        residual = np.concatenate([y - x + la[:, None] * g, values[:, None]], axis=1)
        with np.errstate(all="ignore"):
            solvable = np.abs(np.linalg.det(system)) > 1e-300
            delta = np.zeros((len(active), 4))
            if np.any(solvable):
                delta[solvable] = np.linalg.solve(system[solvable], -residual[solvable][..., None])[
                    ..., 0
                ]
        bad = ~solvable | ~np.all(np.isfinite(delta), axis=1)
        delta[bad] = 0.0
        length = np.linalg.norm(delta[:, :3], axis=1)
        delta *= np.minimum(1.0, 0.25 / np.maximum(length, 1e-300))[:, None]
        foot[active] = y + delta[:, :3]
        lam[active] = la + delta[:, 3]
        small = length <= 1e-12 * scale[active]
        converged[active[small]] = True
        active = active[~small & ~bad]
    # Verify the conditions and reject refinements that moved to a farther
    # critical point of the distance.
    values, g, _ = shape.derivatives(foot, order=1)
    normal = g / np.linalg.norm(g, axis=1, keepdims=True)
    offset = points - foot
    tangential = offset - np.einsum("ni,ni->n", offset, normal)[:, None] * normal
    ok = (
        converged
        & np.all(np.isfinite(foot), axis=1)
        & (np.abs(values) <= 1e-10 * scale)
        & (np.linalg.norm(tangential, axis=1) <= 1e-9 * scale)
        & (
            np.linalg.norm(offset, axis=1)
            <= np.linalg.norm(points - start, axis=1) * (1 + 1e-9) + 1e-12
        )
    )
    foot[~ok] = start[~ok]
    return foot, ok


def ground_truth(shape: Shape, points: np.ndarray) -> dict[str, np.ndarray]:
    """Return exact curvature of ``shape`` at the nearest surface point of each query point.

    Parameters
    ----------
    shape : Shape
        An analytic shape (not :class:`~phantoms.shapes.Jittered`: noise has no
        ground truth; pass its ``base``).
    points : (n, 3) array
        Query points in world mm, e.g. the vertices of a mesh extracted from a
        mask rendered from ``shape``.

    Returns
    -------
    dict of arrays
        ``H``, ``G``, ``k1``, ``k2`` (n,) — the package's signs and units (1/mm, 1/mm²);
        ``foot_points`` (n, 3) — nearest surface points, world mm;
        ``distance`` (n,) — ``|point - foot|`` in mm;
        ``signed_distance`` (n,) — the same, negative for points inside;
        ``normal``, ``d1``, ``d2`` (n, 3) — outward normal and principal
        directions at the foot points;
        ``converged`` (n,) bool — False where the projection could not be
        verified (the foot is then the gradient-flow foot, still on F = 0).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    foot, converged = closest_points(shape, points)
    _, grad, hess = shape.derivatives(foot)
    assert hess is not None
    result = level_set_curvature(grad, hess)
    distance = np.linalg.norm(points - foot, axis=1)
    inside = shape.value(points) < 0
    result.update(
        foot_points=foot,
        distance=distance,
        signed_distance=np.where(inside, -distance, distance),
        converged=converged,
    )
    return result
