"""Second-order forward-mode differentiation of scalar fields on point arrays.

A :class:`Jet` carries, for every point, a value together with its exact
gradient and Hessian with respect to the three world coordinates. Implicit
shapes are written once as ordinary arithmetic on coordinates; evaluated on
plain arrays they give values (fast, for rendering), evaluated on jets they
give exact first and second derivatives (for ground-truth curvature). This
avoids hand-derived Hessians, the usual source of sign and factor slips.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Jet", "Scalar", "cos", "exp", "log", "seed_coordinates", "sqrt"]


class Jet:
    """Value, gradient (n, 3) and optional Hessian (n, 3, 3) of a field at n points."""

    __slots__ = ("grad", "hess", "val")
    # Make numpy defer to Jet's reflected operators (ndarray - Jet, float64 * Jet).
    __array_ufunc__ = None

    def __init__(self, val: np.ndarray, grad: np.ndarray, hess: np.ndarray | None) -> None:
        self.val = val
        self.grad = grad
        self.hess = hess

    # Arithmetic ---------------------------------------------------------------
    def __add__(self, other: Scalar) -> Jet:
        if isinstance(other, Jet):
            hess = None if self.hess is None or other.hess is None else self.hess + other.hess
            return Jet(self.val + other.val, self.grad + other.grad, hess)
        return Jet(self.val + other, self.grad, self.hess)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.val, -self.grad, None if self.hess is None else -self.hess)

    def __sub__(self, other: Scalar) -> Jet:
        return self + (-other)

    def __rsub__(self, other: Scalar) -> Jet:
        return (-self) + other

    def __mul__(self, other: Scalar) -> Jet:
        if isinstance(other, Jet):
            grad = self.val[:, None] * other.grad + other.val[:, None] * self.grad
            hess = None
            if self.hess is not None and other.hess is not None:
                cross = self.grad[:, :, None] * other.grad[:, None, :]
                hess = (
                    self.val[:, None, None] * other.hess
                    + other.val[:, None, None] * self.hess
                    + cross
                    + np.swapaxes(cross, 1, 2)
                )
            return Jet(self.val * other.val, grad, hess)
        factor = np.asarray(other, dtype=np.float64)
        hess = None if self.hess is None else self.hess * _col(factor, 2)
        return Jet(self.val * factor, self.grad * _col(factor, 1), hess)

    __rmul__ = __mul__

    def __truediv__(self, other: Scalar) -> Jet:
        if isinstance(other, Jet):
            return self * _reciprocal(other)
        return self * (1.0 / np.asarray(other, dtype=np.float64))

    def __rtruediv__(self, other: Scalar) -> Jet:
        return _reciprocal(self) * other

    def __pow__(self, exponent: float) -> Jet:
        if exponent == 2:
            return self * self
        p = float(exponent)
        v = self.val
        return _chain(self, v**p, p * v ** (p - 1), p * (p - 1) * v ** (p - 2))


Scalar = Jet | np.ndarray | float


def _col(factor: np.ndarray, extra_dims: int) -> np.ndarray:
    """Reshape a per-point factor so it broadcasts over gradient/Hessian axes."""
    if factor.ndim == 0:
        return factor
    return factor.reshape(factor.shape + (1,) * extra_dims)


def _chain(u: Jet, f: np.ndarray, f1: np.ndarray, f2: np.ndarray) -> Jet:
    """Jet of f(u) given f, f' and f'' evaluated at u."""
    grad = f1[:, None] * u.grad
    hess = None
    if u.hess is not None:
        hess = f1[:, None, None] * u.hess + f2[:, None, None] * (
            u.grad[:, :, None] * u.grad[:, None, :]
        )
    return Jet(f, grad, hess)


def _reciprocal(u: Jet) -> Jet:
    inv = 1.0 / u.val
    return _chain(u, inv, -(inv**2), 2.0 * inv**3)


def sqrt(u: Scalar) -> Scalar:
    """Return the square root of an array or jet."""
    if isinstance(u, Jet):
        r = np.sqrt(u.val)
        return _chain(u, r, 0.5 / r, -0.25 / (r * u.val))
    return np.sqrt(u)


def exp(u: Scalar) -> Scalar:
    """Return the exponential of an array or jet."""
    if isinstance(u, Jet):
        e = np.exp(u.val)
        return _chain(u, e, e, e)
    return np.exp(u)


def log(u: Scalar) -> Scalar:
    """Return the natural logarithm of an array or jet."""
    if isinstance(u, Jet):
        inv = 1.0 / u.val
        return _chain(u, np.log(u.val), inv, -(inv**2))
    return np.log(u)


def cos(u: Scalar) -> Scalar:
    """Return the cosine of an array or jet."""
    if isinstance(u, Jet):
        c = np.cos(u.val)
        return _chain(u, c, -np.sin(u.val), -c)
    return np.cos(u)


def value_of(u: Scalar) -> np.ndarray:
    """Return the plain values of an array or jet."""
    return u.val if isinstance(u, Jet) else np.asarray(u)


def seed_coordinates(points: np.ndarray, *, order: int = 2) -> tuple[Jet, Jet, Jet]:
    """Return the three coordinate jets (x, y, z) of points, shape (n, 3).

    ``order=1`` skips Hessians (half the work when only gradients are needed).
    """
    points = np.asarray(points, dtype=np.float64)
    n = points.shape[0]
    jets = []
    for axis in range(3):
        grad = np.zeros((n, 3))
        grad[:, axis] = 1.0
        hess = np.zeros((n, 3, 3)) if order >= 2 else None
        jets.append(Jet(points[:, axis].copy(), grad, hess))
    return jets[0], jets[1], jets[2]
