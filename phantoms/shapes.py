"""Analytic implicit shapes in world millimetres, each with a pose.

Every shape is an implicit function ``F(x)`` of world points with ``F < 0``
inside, ``F = 0`` on the surface and ``F > 0`` outside. The fields are written
once as arithmetic on coordinates: evaluated on arrays they give values (for
rendering masks), evaluated on :class:`~phantoms._jets.Jet` objects they give
exact gradients and Hessians (for ground-truth curvature, see
:mod:`phantoms.truth`).

All fields here are *distance-like*: ``|grad F| <= 1`` everywhere, with
equality on the surface of spheres and tori and on the narrow sides of
ellipsoids. Hence ``|F(x)|`` never exceeds the distance from ``x`` to the
surface — the property that bounds the work of rendering and of boundary
jitter.

A shape's pose is ``rotation`` (3×3 orthogonal) and ``centre`` (mm): a point
``p`` in the shape's own frame sits at ``rotation @ p + centre`` in its
parent's frame (the world for a top-level shape, the union's frame for the
parts of a :class:`SmoothUnion`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from phantoms import _jets
from phantoms._jets import Jet, Scalar

__all__ = [
    "Ellipsoid",
    "Jittered",
    "Shape",
    "SmoothUnion",
    "Sphere",
    "Torus",
    "lobulated",
    "random_rotation",
    "rotation_about",
    "spiculated",
]

Coordinates = tuple[Scalar, Scalar, Scalar]


def _as_rotation(matrix: object) -> np.ndarray:
    rotation = np.asarray(matrix, dtype=np.float64)
    if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9):
        raise ValueError(f"a pose rotation must be an orthogonal 3×3 matrix, got {rotation!r}")
    return rotation


def _as_point(point: object) -> np.ndarray:
    centre = np.asarray(point, dtype=np.float64)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise ValueError(f"a centre must be 3 finite numbers, got {point!r}")
    return centre


@dataclass(frozen=True, eq=False)
class Shape(ABC):
    """An implicit shape ``F(x) < 0`` inside, posed by ``rotation`` and ``centre``."""

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3), kw_only=True)
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3), kw_only=True)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotation", _as_rotation(self.rotation))
        object.__setattr__(self, "centre", _as_point(self.centre))

    # What each shape defines -------------------------------------------------
    @abstractmethod
    def _local_field(self, x: Scalar, y: Scalar, z: Scalar) -> Scalar:
        """Return F at points given in the shape's own frame."""

    @abstractmethod
    def _local_bounds(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        """Return (low, high) corners of a box, in the shape's own frame,
        containing the sublevel set ``F < level``."""

    def _local_closest(self, points: np.ndarray) -> np.ndarray | None:
        """Return exact closest surface points (own frame), or None if the
        shape has no closed form (the generic projection is used then)."""
        return None

    # Frames --------------------------------------------------------------------
    def _to_local(self, x: Scalar, y: Scalar, z: Scalar) -> Coordinates:
        r, c = self.rotation, self.centre
        dx, dy, dz = x - c[0], y - c[1], z - c[2]
        if np.array_equal(r, np.eye(3)):
            return dx, dy, dz
        # local = rotationᵀ (p - centre): row a of rotationᵀ is column a.
        # (Written out rather than as a matrix product: the same code serves
        # jets, and for (n, 3) @ (3, 3) BLAS is slower than nine axpys.)
        lx, ly, lz = (r[0, a] * dx + r[1, a] * dy + r[2, a] * dz for a in range(3))
        return lx, ly, lz

    def field(self, x: Scalar, y: Scalar, z: Scalar) -> Scalar:
        """Return F at points given as coordinates in the parent frame."""
        return self._local_field(*self._to_local(x, y, z))

    # Public evaluation in world coordinates ------------------------------------
    def value(self, points: np.ndarray) -> np.ndarray:
        """Return F at world points, shape (n, 3) → (n,)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return np.asarray(self.field(points[:, 0], points[:, 1], points[:, 2]))

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Return a boolean array, True where world points lie inside (F < 0)."""
        return self.value(points) < 0

    def derivatives(
        self, points: np.ndarray, *, order: int = 2
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Return exact F (n,), gradient (n, 3) and Hessian (n, 3, 3) at world points.

        ``order=1`` returns ``None`` for the Hessian and is about twice as fast.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        jet = self.field(*_jets.seed_coordinates(points, order=order))
        if not isinstance(jet, Jet):  # a constant field
            n = points.shape[0]
            return np.broadcast_to(jet, (n,)).copy(), np.zeros((n, 3)), np.zeros((n, 3, 3))
        return jet.val, jet.grad, jet.hess

    def bounds(self, *, level: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Return (low, high) corners of a world box containing ``F < level``.

        Exact (conservative) for the primitives; for a :class:`SmoothUnion`
        see its notes. :func:`phantoms.render.render_mask` grows the grid if
        the mask ever reaches its outer margin.
        """
        return self._parent_box(level)

    def _parent_box(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        """Return a box in the parent frame containing ``F < level``."""
        return _posed_box(self._local_bounds(level), self.rotation, self.centre)

    def closest_points(self, points: np.ndarray) -> np.ndarray | None:
        """Return exact closest surface points in world mm, or None without a closed form."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        local = (points - self.centre) @ self.rotation
        foot = self._local_closest(local)
        if foot is None:
            return None
        return foot @ self.rotation.T + self.centre


def _posed_box(
    box: tuple[np.ndarray, np.ndarray], rotation: np.ndarray, centre: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    low, high = box
    corners = np.array(
        [
            [(low, high)[i][0], (low, high)[j][1], (low, high)[k][2]]
            for i in (0, 1)
            for j in (0, 1)
            for k in (0, 1)
        ]
    )
    world = corners @ rotation.T + centre
    return world.min(axis=0), world.max(axis=0)


@dataclass(frozen=True, eq=False)
class Sphere(Shape):
    """Ball of ``radius`` mm: ``F = |p| - radius`` (the exact signed distance)."""

    radius: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.radius > 0:
            raise ValueError(f"Sphere radius must be > 0, got {self.radius!r}")

    def _local_field(self, x: Scalar, y: Scalar, z: Scalar) -> Scalar:
        return _jets.sqrt(x * x + y * y + z * z) - self.radius

    def _local_bounds(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        r = self.radius + max(level, -self.radius)
        return np.full(3, -r), np.full(3, r)

    def _local_closest(self, points: np.ndarray) -> np.ndarray:
        norm = np.linalg.norm(points, axis=1, keepdims=True)
        # The centre is equidistant from the whole sphere: pick +x.
        direction = np.where(norm > 0, points / np.where(norm > 0, norm, 1.0), [1.0, 0.0, 0.0])
        return self.radius * direction


@dataclass(frozen=True, eq=False)
class Ellipsoid(Shape):
    """Ellipsoid with ``semi_axes`` (a, b, c) mm along its own x, y, z axes.

    ``F = s·(q - 1)`` with ``q = sqrt((x/a)² + (y/b)² + (z/c)²)`` and ``s`` the
    smallest semi-axis, so that ``|grad F| <= 1`` (distance-like).
    """

    semi_axes: tuple[float, float, float] = (12.0, 8.0, 6.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        axes = tuple(float(a) for a in self.semi_axes)
        if len(axes) != 3 or not all(a > 0 for a in axes):
            raise ValueError(f"Ellipsoid semi_axes must be 3 positive numbers, got {axes!r}")
        object.__setattr__(self, "semi_axes", axes)

    def _local_field(self, x: Scalar, y: Scalar, z: Scalar) -> Scalar:
        a, b, c = self.semi_axes
        xa, yb, zc = x * (1.0 / a), y * (1.0 / b), z * (1.0 / c)
        return min(self.semi_axes) * (_jets.sqrt(xa * xa + yb * yb + zc * zc) - 1.0)

    def _local_bounds(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        scale = max(1.0 + level / min(self.semi_axes), 0.0)
        half = np.asarray(self.semi_axes) * scale
        return -half, half

    def _local_closest(self, points: np.ndarray) -> np.ndarray:
        return _ellipsoid_closest(points, np.asarray(self.semi_axes))

    def _parent_box(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        # The exact box of a rotated ellipsoid: half-extent along parent axis j
        # is |row j of (rotation · diag(semi-axes))|.
        high = self._local_bounds(level)[1]
        half = np.linalg.norm(self.rotation * high[None, :], axis=1)
        return self.centre - half, self.centre + half


@dataclass(frozen=True, eq=False)
class Torus(Shape):
    """Torus around its own z axis: tube radius ``minor_radius`` on a circle of
    ``major_radius`` (mm). ``F`` is the exact signed distance. Principal
    curvatures: 1/r around the tube and cos v/(R + r cos v) along it."""

    major_radius: float = 10.0
    minor_radius: float = 4.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.minor_radius < self.major_radius:
            raise ValueError(
                "Torus needs 0 < minor_radius < major_radius, got "
                f"{self.minor_radius!r}, {self.major_radius!r}"
            )

    def _local_field(self, x: Scalar, y: Scalar, z: Scalar) -> Scalar:
        ring = _jets.sqrt(x * x + y * y) - self.major_radius
        return _jets.sqrt(ring * ring + z * z) - self.minor_radius

    def _local_bounds(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        tube = self.minor_radius + max(level, -self.minor_radius)
        out = self.major_radius + tube
        return np.array([-out, -out, -tube]), np.array([out, out, tube])

    def _local_closest(self, points: np.ndarray) -> np.ndarray:
        planar = points[:, :2]
        rho = np.linalg.norm(planar, axis=1, keepdims=True)
        # On the axis every ring point is equally close: pick +x.
        radial = np.where(rho > 0, planar / np.where(rho > 0, rho, 1.0), [1.0, 0.0])
        core = np.column_stack([self.major_radius * radial, np.zeros(len(points))])
        offset = points - core
        dist = np.linalg.norm(offset, axis=1, keepdims=True)
        outward = np.column_stack([radial, np.zeros(len(points))])
        direction = np.where(dist > 0, offset / np.where(dist > 0, dist, 1.0), outward)
        return core + self.minor_radius * direction


@dataclass(frozen=True, eq=False)
class SmoothUnion(Shape):
    """C∞ union of ``parts`` blended over about ``blend`` mm.

    ``F = -blend·log Σ exp(-F_i/blend)`` (a soft minimum of the parts' fields).
    Far from the other parts it equals the nearest part's field to within
    ``blend·exp(-gap/blend)``; where parts meet it fills the crease with a
    fillet of radius about ``blend``, so curvature is defined everywhere.
    The parts are posed in the union's frame.
    """

    parts: tuple[Shape, ...] = ()
    blend: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "parts", tuple(self.parts))
        if not self.parts:
            raise ValueError("SmoothUnion needs at least one part")
        if not self.blend > 0:
            raise ValueError(f"SmoothUnion blend must be > 0 mm, got {self.blend!r}")

    def _local_field(self, x: Scalar, y: Scalar, z: Scalar) -> Scalar:
        fields = [part.field(x, y, z) for part in self.parts]
        # Shifting by the pointwise minimum (a constant for the derivatives)
        # keeps exp() in range; the identity is exact for any shift.
        shift = np.minimum.reduce([_jets.value_of(f) for f in fields])
        total: Scalar = 0.0
        for f in fields:
            total = total + _jets.exp((f - shift) * (-1.0 / self.blend))
        return shift - self.blend * _jets.log(total)

    def _local_bounds(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        # The parts' boxes at ``level`` widened by the largest possible fillet
        # inflation, blend·log(n) mm. (A rigorous bound in field units,
        # min F_i < level + blend·log n, is useless along thin needles whose
        # fields are compressed ~length/width times; where a needle tip is far
        # from the other parts the union equals the needle to ~exp(-gap/blend).)
        grow = self.blend * np.log(len(self.parts))
        boxes = [p._parent_box(level) for p in self.parts]
        low = np.min([b[0] for b in boxes], axis=0) - grow
        high = np.max([b[1] for b in boxes], axis=0) + grow
        return low, high


@dataclass(frozen=True, eq=False)
class Jittered(Shape):
    """``base`` with its surface displaced along the normal by a smooth random field.

    ``F = F_base + amplitude·n(x)·|grad F_base|`` with
    ``n(x) = sqrt(2/M)·Σ_m cos(k_m·x + φ_m)`` (unit variance, M plane waves),
    so the boundary moves by about ``amplitude·n(x)`` mm everywhere, also at
    thin spicule tips where ``F_base`` is compressed. For segmentation noise in
    masks only: it has no ground-truth curvature (use ``base`` for that).
    ``wavevectors`` (M, 3) are in rad/mm, ``phases`` (M,) in rad, world frame.
    """

    base: Shape = field(default_factory=Sphere)
    amplitude: float = 0.3
    wavevectors: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    phases: np.ndarray = field(default_factory=lambda: np.zeros(1))

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "wavevectors", np.asarray(self.wavevectors, float).reshape(-1, 3))
        object.__setattr__(self, "phases", np.asarray(self.phases, float).reshape(-1))

    @property
    def max_displacement(self) -> float:
        """Upper bound of ``|amplitude·n(x)|`` in mm."""
        return float(abs(self.amplitude) * np.sqrt(2.0 * len(self.phases)))

    def noise(self, points: np.ndarray) -> np.ndarray:
        """Return the unit-variance noise field n at world points (n, 3) → (n,)."""
        arguments = points @ self.wavevectors.T + self.phases
        return np.sqrt(2.0 / len(self.phases)) * np.cos(arguments).sum(axis=1)

    def _local_field(self, x: Scalar, y: Scalar, z: Scalar) -> Scalar:
        if any(isinstance(u, Jet) for u in (x, y, z)):
            raise NotImplementedError(
                "Jittered shapes have no ground-truth derivatives; use .base for curvature"
            )
        points = np.stack([x, y, z], axis=-1).reshape(-1, 3)  # type: ignore[list-item]
        values = self.base.value(points)
        # |grad F_base| <= 1, so beyond the maximal displacement the sign
        # cannot change: only the thin shell needs gradients.
        shell = np.abs(values) <= self.max_displacement
        if np.any(shell):
            _, grad, _ = self.base.derivatives(points[shell], order=1)
            values[shell] += (
                self.amplitude * self.noise(points[shell]) * np.linalg.norm(grad, axis=1)
            )
        return values.reshape(np.shape(np.asarray(x)))

    def _local_bounds(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        return self.bounds(level=level)

    def bounds(self, *, level: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Return (low, high) of a world box containing ``F < level``: the base's
        box widened by 1.5 × ``max_displacement`` mm (the jitter moves the base
        surface along its normal by at most about that much; widening the
        base's *level* instead would balloon along compressed needle fields)."""
        low, high = self.base.bounds(level=level)
        grow = 1.5 * self.max_displacement
        return low - grow, high + grow

    @classmethod
    def random(
        cls,
        base: Shape,
        *,
        amplitude: float,
        wavelength: tuple[float, float],
        n_waves: int = 12,
        rng: np.random.Generator,
    ) -> Jittered:
        """Return ``base`` jittered by ``n_waves`` plane waves of random direction,
        phase and wavelength (uniform in ``wavelength`` mm), RMS ``amplitude`` mm."""
        directions = rng.normal(size=(n_waves, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        lengths = rng.uniform(wavelength[0], wavelength[1], size=n_waves)
        phases = rng.uniform(0.0, 2.0 * np.pi, size=n_waves)
        return cls(
            base=base,
            amplitude=amplitude,
            wavevectors=directions * (2.0 * np.pi / lengths)[:, None],
            phases=phases,
        )


# Exact closest points on an ellipsoid -----------------------------------------


def _ellipsoid_closest(points: np.ndarray, semi_axes: np.ndarray) -> np.ndarray:
    """Return the closest points on an axis-aligned ellipsoid (Eberly's method).

    With the point folded into the first octant, the foot is
    ``x_i = a_i² y_i / (t + a_i²)`` for the unique root ``t > -a_min²`` of
    ``Σ (a_i y_i / (t + a_i²))² = 1``; the root is bracketed and found by
    bisection to machine precision (exact for practical purposes). Points inside
    whose root would fall below ``-a_min²`` (the medial region of the smallest
    axis) take Eberly's interior solution.
    """
    order = np.argsort(-semi_axes)  # a0 >= a1 >= a2
    a = semi_axes[order]
    signs = np.where(points[:, order] < 0, -1.0, 1.0)
    y = np.abs(points[:, order])
    a2 = a * a
    # g(t) = Σ (a_i y_i/(t + a_i²))² - 1 decreases on t > -a2[2] where y2 > 0.
    lo = np.full(len(y), -a2[2])
    hi = np.full(len(y), 0.0)
    outside = np.sum((y / a) ** 2, axis=1) > 1
    hi[outside] = np.linalg.norm(a * y, axis=1)[outside]  # g(|a∘y|) <= 0
    # Inside points on the smallest-axis plane may have their root below the
    # bracket; detect with g at the bracket's low end (y2 = 0 term vanishes).
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            g = np.sum((a * y / (mid[:, None] + a2)) ** 2, axis=1) - 1
            lo = np.where(g > 0, mid, lo)
            hi = np.where(g > 0, hi, mid)
            if np.all(hi - lo <= 4 * np.finfo(float).eps * np.maximum(1.0, np.abs(hi))):
                break
        t = 0.5 * (lo + hi)
        foot = a2 * y / (t[:, None] + a2)
    # Medial case: y2 == 0 and the 2-D root lies below -a2[2]; then
    # x_i = a_i² y_i/(a_i² - a2²) for i < 2 and x2 from the ellipsoid equation.
    flat = y[:, 2] == 0
    if np.any(flat):
        with np.errstate(divide="ignore", invalid="ignore"):
            planar = a2[:2] * y[flat, :2] / (a2[:2] - a2[2])
            rest = 1 - np.sum((planar / a[:2]) ** 2, axis=1)
        medial = (rest > 0) & np.all(np.isfinite(planar), axis=1)
        idx = np.flatnonzero(flat)[medial]
        foot[idx, :2] = planar[medial]
        foot[idx, 2] = a[2] * np.sqrt(rest[medial])
    result = np.empty_like(points)
    result[:, order] = signs * foot
    return result


# Poses ---------------------------------------------------------------------------


def rotation_about(axis: Sequence[float], angle: float) -> np.ndarray:
    """Return the 3×3 rotation by ``angle`` radians about ``axis`` (right-handed)."""
    u = np.asarray(axis, dtype=np.float64)
    u = u / np.linalg.norm(u)
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Return a rotation drawn uniformly from SO(3) (QR of a Gaussian matrix)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


# Lesion-like shapes ------------------------------------------------------------------


def _body_surface_points(semi_axes: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Return where rays from the body centre along ``directions`` leave the body."""
    directions = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    scale = 1.0 / np.sqrt(np.sum((directions / semi_axes) ** 2, axis=1))
    return directions * scale[:, None]


def _body_normals(semi_axes: np.ndarray, surface_points: np.ndarray) -> np.ndarray:
    normals = surface_points / semi_axes**2
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def _frame_with_x(direction: np.ndarray) -> np.ndarray:
    """Return a rotation whose first column is ``direction`` (unit)."""
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    second = np.cross(direction, helper)
    second /= np.linalg.norm(second)
    return np.column_stack([direction, second, np.cross(direction, second)])


def _lobe_parts(
    semi_axes: np.ndarray,
    directions: np.ndarray,
    radii: np.ndarray,
    protrusion: np.ndarray,
) -> list[Shape]:
    surface = _body_surface_points(semi_axes, directions)
    normals = _body_normals(semi_axes, surface)
    centres = surface + normals * ((protrusion - 1.0) * radii)[:, None]
    return [Sphere(radius=float(r), centre=c) for r, c in zip(radii, centres, strict=True)]


def lobulated(
    semi_axes: Sequence[float],
    *,
    lobe_directions: np.ndarray,
    lobe_radii: Sequence[float],
    lobe_protrusion: float | Sequence[float] = 0.5,
    blend: float = 1.0,
    rotation: np.ndarray | None = None,
    centre: Sequence[float] = (0.0, 0.0, 0.0),
) -> SmoothUnion:
    """Return an ellipsoidal body with spherical lobes, smoothly blended.

    Parameters
    ----------
    semi_axes : 3 floats
        Body ellipsoid semi-axes in mm (in the shape's own frame).
    lobe_directions : (m, 3) array
        Directions from the body centre; each lobe sits where the ray leaves
        the body, centred on the body's normal there.
    lobe_radii : m floats
        Lobe radii in mm.
    lobe_protrusion : float or m floats
        How far each lobe stands out of the body, as a fraction of its radius
        (0 = its outermost point touches the body surface from inside,
        1 = centred on the body surface).
    blend : float
        Fillet size in mm where lobes meet the body (see :class:`SmoothUnion`).
    rotation, centre
        Pose of the whole lesion in the world.
    """
    axes = np.asarray(semi_axes, dtype=np.float64)
    radii = np.asarray(lobe_radii, dtype=np.float64).reshape(-1)
    dirs = np.asarray(lobe_directions, dtype=np.float64).reshape(-1, 3)
    protrude = np.broadcast_to(np.asarray(lobe_protrusion, dtype=np.float64), radii.shape)
    parts: list[Shape] = [Ellipsoid(semi_axes=(axes[0], axes[1], axes[2]))]
    parts += _lobe_parts(axes, dirs, radii, protrude)
    return SmoothUnion(
        parts=tuple(parts),
        blend=blend,
        rotation=np.eye(3) if rotation is None else rotation,
        centre=np.asarray(centre, dtype=np.float64),
    )


def spicule_needles(
    semi_axes: np.ndarray,
    directions: np.ndarray,
    lengths: np.ndarray,
    widths: np.ndarray,
    *,
    buried_fraction: float = 0.5,
) -> list[Shape]:
    """Return needle ellipsoids standing on an ellipsoidal body's normals.

    A needle of visible ``length`` L and base ``width`` w (mm, full width where
    it leaves the body) is a prolate ellipsoid with half-length
    ``A = L/(1-β)`` and half-width ``b = (w/2)/sqrt(1-β²)``, centred ``β·A``
    inside the body, so the protruding part tapers from width w to a rounded
    tip of curvature ``A/b²``. β is ``buried_fraction``, lowered per needle
    where needed so the buried end, ``(1+β)·A`` deep, stays within 80 % of the
    body's chord along the needle (it must not poke out on the far side).
    """
    surface = _body_surface_points(semi_axes, directions)
    normals = _body_normals(semi_axes, surface)
    # Chord through the body from the base point along -normal.
    chord = (
        2
        * np.sum(surface * normals / semi_axes**2, axis=1)
        / np.sum((normals / semi_axes) ** 2, axis=1)
    )
    room = 0.8 * chord
    beta = np.clip((room - lengths) / (room + lengths), 0.0, float(buried_fraction))
    half_length = lengths / (1.0 - beta)
    half_width = 0.5 * widths / np.sqrt(1.0 - beta**2)
    centres = surface - normals * (beta * half_length)[:, None]
    return [
        Ellipsoid(semi_axes=(float(h), float(w), float(w)), rotation=_frame_with_x(n), centre=c)
        for h, w, n, c in zip(half_length, half_width, normals, centres, strict=True)
    ]


def spiculated(
    semi_axes: Sequence[float],
    *,
    spicule_directions: np.ndarray,
    spicule_lengths: Sequence[float],
    spicule_widths: Sequence[float],
    lobe_directions: np.ndarray | None = None,
    lobe_radii: Sequence[float] = (),
    lobe_protrusion: float | Sequence[float] = 0.5,
    blend: float = 0.4,
    buried_fraction: float = 0.5,
    rotation: np.ndarray | None = None,
    centre: Sequence[float] = (0.0, 0.0, 0.0),
) -> SmoothUnion:
    """Return an ellipsoidal body (optionally lobed) with thin spicules, smoothly blended.

    Parameters
    ----------
    semi_axes : 3 floats
        Body ellipsoid semi-axes in mm.
    spicule_directions : (m, 3) array
        Directions from the body centre; each spicule grows along the body's
        normal where the ray leaves the body.
    spicule_lengths, spicule_widths : m floats
        Visible length beyond the body and base width, mm (spicules are
        typically 1–3 mm wide and several mm long).
    lobe_directions, lobe_radii, lobe_protrusion
        Optional lobes, as in :func:`lobulated`.
    blend : float
        Fillet size in mm (see :class:`SmoothUnion`).
    buried_fraction : float
        See :func:`spicule_needles`.
    rotation, centre
        Pose of the whole lesion in the world.
    """
    axes = np.asarray(semi_axes, dtype=np.float64)
    parts: list[Shape] = [Ellipsoid(semi_axes=(axes[0], axes[1], axes[2]))]
    radii = np.asarray(lobe_radii, dtype=np.float64).reshape(-1)
    if radii.size:
        dirs = np.asarray(lobe_directions, dtype=np.float64).reshape(-1, 3)
        protrude = np.broadcast_to(np.asarray(lobe_protrusion, dtype=np.float64), radii.shape)
        parts += _lobe_parts(axes, dirs, radii, protrude)
    parts += spicule_needles(
        axes,
        np.asarray(spicule_directions, dtype=np.float64).reshape(-1, 3),
        np.asarray(spicule_lengths, dtype=np.float64).reshape(-1),
        np.asarray(spicule_widths, dtype=np.float64).reshape(-1),
        buried_fraction=buried_fraction,
    )
    return SmoothUnion(
        parts=tuple(parts),
        blend=blend,
        rotation=np.eye(3) if rotation is None else rotation,
        centre=np.asarray(centre, dtype=np.float64),
    )
