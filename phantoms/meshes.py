"""Analytic triangle meshes with known curvature, for tests and benchmarks.

Every function returns ``(vertices, faces)`` (float64 (n, 3), intp (m, 3)),
counter-clockwise seen from outside (closed surfaces) or from +z (height
fields), so normals point outwards / upwards and a convex bump has H > 0.

- :func:`icosphere`, :func:`spherical_cap` — sphere, H = 1/R, G = 1/R².
- :func:`torus`, :func:`torus_curvature` — parametric torus grid (optionally
  jittered tangentially, staying on the exact torus) and its analytic
  curvatures and principal directions.
- :func:`lattice` and the height fields :func:`pike`, :func:`egg_crate`,
  :func:`apex` — the paper's Sec. 3.1 experiments.
- :func:`saddle`, :func:`plane` — height-field patches.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "apex",
    "egg_crate",
    "icosphere",
    "lattice",
    "perturbed",
    "pike",
    "plane",
    "saddle",
    "spherical_cap",
    "torus",
    "torus_curvature",
]


def icosphere(subdivisions: int = 3, *, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Return an icosphere (trimesh's) of ``radius`` with ``20·4**subdivisions`` faces."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.intp)


def _compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.unique(faces)
    remap = np.full(vertices.shape[0], -1, dtype=np.intp)
    remap[used] = np.arange(used.size)
    return vertices[used], remap[faces]


def spherical_cap(
    subdivisions: int = 4, *, radius: float = 1.0, z_min: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Return the open cap ``z > z_min·radius`` of an icosphere (faces wholly inside)."""
    v, f = icosphere(subdivisions, radius=radius)
    keep = (v[f, 2] > z_min * radius).all(axis=1)
    return _compact(v, f[keep])


def torus(
    n_major: int = 64,
    n_minor: int = 32,
    *,
    R: float = 2.5,
    r: float = 1.0,
    jitter: float = 0.0,
    seed: int | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Return a torus grid of ``2·n_major·n_minor`` faces around the z axis.

    ``P(φ, θ) = ((R + r cos θ) cos φ, (R + r cos θ) sin φ, r sin θ)``.
    ``jitter`` in [0, 0.5) moves each vertex by up to ``jitter`` grid cells in
    both parameters (uniformly at random): an irregular triangulation whose
    vertices still lie exactly on the torus.
    """
    if not 0.0 <= jitter < 0.5:
        raise ValueError(f"jitter must be in [0, 0.5), got {jitter}")
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    phi = i.astype(float)
    theta = j.astype(float)
    if jitter > 0.0:
        rng = np.random.default_rng(seed)
        phi = phi + rng.uniform(-jitter, jitter, phi.shape)
        theta = theta + rng.uniform(-jitter, jitter, theta.shape)
    phi *= 2.0 * np.pi / n_major
    theta *= 2.0 * np.pi / n_minor
    rho = R + r * np.cos(theta)
    v = np.stack([rho * np.cos(phi), rho * np.sin(phi), r * np.sin(theta)], axis=-1).reshape(-1, 3)
    idx = (i * n_minor + j).reshape(n_major, n_minor)
    i1 = np.roll(idx, -1, axis=0)
    v00, v10 = idx, i1
    v01, v11 = np.roll(idx, -1, axis=1), np.roll(i1, -1, axis=1)
    f = np.concatenate(
        [
            np.stack([v00, v10, v11], axis=-1).reshape(-1, 3),
            np.stack([v00, v11, v01], axis=-1).reshape(-1, 3),
        ]
    )
    return v, f.astype(np.intp)


def torus_curvature(
    vertices: np.ndarray, *, R: float = 2.5, r: float = 1.0
) -> dict[str, np.ndarray]:
    """Return the analytic curvature of the torus at (points near) ``vertices``.

    Keys: ``H``, ``G``, ``k1`` (= 1/r, around the tube), ``k2``
    (= cos θ/(R + r cos θ), around the axis), ``normal`` (outward) and
    ``direction`` (unit tangent of the tube circle, the k1 direction, which
    has the largest |curvature| when R > 2r).
    """
    x, y, z = vertices[:, 0], vertices[:, 1], vertices[:, 2]
    phi = np.arctan2(y, x)
    theta = np.arctan2(z, np.hypot(x, y) - R)
    k1 = np.full(vertices.shape[0], 1.0 / r)
    k2 = np.cos(theta) / (R + r * np.cos(theta))
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    return {
        "H": 0.5 * (k1 + k2),
        "G": k1 * k2,
        "k1": k1,
        "k2": k2,
        "normal": np.stack([ct * cp, ct * sp, st], axis=-1),
        "direction": np.stack([-st * cp, -st * sp, ct], axis=-1),
    }


def lattice(
    kind: str = "equilateral", *, size: int = 8, spacing: float = 1.0
) -> tuple[np.ndarray, np.ndarray, int]:
    """Return a flat lattice ``(vertices, faces, centre)`` in the plane z = 0.

    ``kind``: ``"equilateral"`` (valence 6, equilateral triangles),
    ``"square"`` (squares cut by parallel diagonals, valence 6) or
    ``"union_jack"`` (alternating diagonals, valence 4 and 8; the centre has
    valence 8). ``size`` cells from the centre to each side; ``centre`` is
    the index of the vertex at the origin.
    """
    n = 2 * size + 1
    if kind == "equilateral":
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")  # i along x, j rows
        x = (i - size) + 0.5 * ((j % 2) - (size % 2))
        y = (j - size) * (np.sqrt(3.0) / 2.0)
        idx = i * n + j
        tris = []
        for parity in (0, 1):  # loop over two row parities, not over faces
            rows = np.arange(parity, n - 1, 2)
            a = idx[:-1][:, rows]
            b = idx[1:][:, rows]  # i + 1, same row
            a_up = idx[:-1][:, rows + 1]
            b_up = idx[1:][:, rows + 1]
            if (parity + size) % 2 == 0:  # this row is not shifted; the next one is
                tris += [np.stack([a, b, a_up], -1), np.stack([b, b_up, a_up], -1)]
            else:  # this row is shifted by +1/2; the next one is not
                tris += [np.stack([a, b_up, a_up], -1), np.stack([a, b, b_up], -1)]
        f = np.concatenate([t.reshape(-1, 3) for t in tris])
    elif kind in ("square", "union_jack"):
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        x = (i - size).astype(float)
        y = (j - size).astype(float)
        idx = i * n + j
        v00, v10 = idx[:-1, :-1], idx[1:, :-1]
        v01, v11 = idx[:-1, 1:], idx[1:, 1:]
        if kind == "square":
            main = np.ones(v00.shape, dtype=bool)
        else:
            ci, cj = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
            main = ((ci + cj) % 2) == 0  # the centre vertex touches four main diagonals
        t1 = np.where(main[..., None], np.stack([v00, v10, v11], -1), np.stack([v00, v10, v01], -1))
        t2 = np.where(main[..., None], np.stack([v00, v11, v01], -1), np.stack([v10, v11, v01], -1))
        f = np.concatenate([t1.reshape(-1, 3), t2.reshape(-1, 3)])
    else:
        raise ValueError(f"unknown lattice kind {kind!r}")
    v = np.stack([x.ravel() * spacing, y.ravel() * spacing, np.zeros(n * n)], axis=-1)
    centre = int(np.argmin(np.einsum("ij,ij->i", v, v)))
    return v.astype(np.float64), f.astype(np.intp), centre


def pike(
    kind: str = "equilateral", *, height: float = 0.3, size: int = 6, spacing: float = 1.0
) -> tuple[np.ndarray, np.ndarray, int]:
    """Return a flat lattice with its centre vertex raised by ``height`` (paper case 2)."""
    v, f, c = lattice(kind, size=size, spacing=spacing)
    v[c, 2] = height
    return v, f, c


def egg_crate(
    kind: str = "square", *, height: float = 0.1, size: int = 6, spacing: float = 1.0
) -> tuple[np.ndarray, np.ndarray, int]:
    """Return a checkerboard ±``height`` lattice, the highest mode (paper case 3).

    Only the 2-colourable lattices (``"square"``, ``"union_jack"``) qualify.
    """
    if kind not in ("square", "union_jack"):
        raise ValueError("egg_crate needs a 2-colourable lattice: 'square' or 'union_jack'")
    v, f, c = lattice(kind, size=size, spacing=spacing)
    parity = np.rint(v[:, 0] / spacing + v[:, 1] / spacing).astype(int) % 2
    v[:, 2] = np.where(parity == 0, height, -height)
    return v, f, c


def apex(
    kind: str = "equilateral", *, radius: float = 20.0, size: int = 6, spacing: float = 1.0
) -> tuple[np.ndarray, np.ndarray, int]:
    """Return a lattice lifted onto a sphere cap ``z = sqrt(ρ² − x² − y²) − ρ`` (paper case 1).

    The apex (centre) has H = 1/ρ and G = 1/ρ² with ``ρ = radius``.
    """
    v, f, c = lattice(kind, size=size, spacing=spacing)
    v[:, 2] = np.sqrt(radius**2 - v[:, 0] ** 2 - v[:, 1] ** 2) - radius
    return v, f, c


def saddle(
    *, size: int = 10, spacing: float = 0.1, curvature: float = 1.0
) -> tuple[np.ndarray, np.ndarray, int]:
    """Return ``z = c(x² − y²)/2`` on a square lattice; at the centre k = ±c, G = −c²."""
    v, f, centre = lattice("square", size=size, spacing=spacing)
    v[:, 2] = 0.5 * curvature * (v[:, 0] ** 2 - v[:, 1] ** 2)
    return v, f, centre


def plane(
    kind: str = "equilateral", *, size: int = 6, spacing: float = 1.0, tilt: float = 0.3
) -> tuple[np.ndarray, np.ndarray]:
    """Return a flat lattice, tilted by ``tilt`` rad about the x axis."""
    v, f, _ = lattice(kind, size=size, spacing=spacing)
    c, s = np.cos(tilt), np.sin(tilt)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return v @ rot.T, f


def perturbed(
    vertices: np.ndarray, faces: np.ndarray, *, amplitude: float, seed: int | None = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Return a copy with every vertex moved uniformly in ``[−amplitude, amplitude]³``."""
    rng = np.random.default_rng(seed)
    return vertices + rng.uniform(-amplitude, amplitude, vertices.shape), faces.copy()
