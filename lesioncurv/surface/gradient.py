"""The gradient of a 3-D grid at one node, as :func:`numpy.gradient` computes it.

One home for the formulas every kernel that needs a field's gradient node by
node uses — the detail-keeping union of the level-set mode
(:mod:`lesioncurv.surface.modes`) and the trilinear sampler of the relaxation
(:mod:`lesioncurv.surface.remesh`) — instead of ``np.gradient``'s three
gradient volumes. The helpers take the three spacings at once, so each is
compiled once (not once per literal axis), and are inlined into their callers.
"""

from __future__ import annotations

from numba import njit

__all__ = ["interior_gradient", "node_gradient"]


@njit(cache=True, error_model="numpy", inline="always")
def interior_gradient(field, i, j, k, step0, step1, step2):  # pragma: no cover - compiled
    """Return :func:`node_gradient` at a node known to be inside (``0 < i < nx − 1``, ...).

    Central differences ``(f[i+1] − f[i−1])/(2·step)`` without the border
    clamps, for callers that check a whole cell of nodes at once (the clamps
    per node cost the trilinear sampler a quarter of its time).
    """
    return (
        (field[i + 1, j, k] - field[i - 1, j, k]) / (2.0 * step0),
        (field[i, j + 1, k] - field[i, j - 1, k]) / (2.0 * step1),
        (field[i, j, k + 1] - field[i, j, k - 1]) / (2.0 * step2),
    )


@njit(cache=True, error_model="numpy", inline="always")
def _scaled_difference(difference, index, n, step):  # pragma: no cover - compiled
    """One component from ``f[index + 1] − f[index − 1]`` (clamped to the grid): central
    inside, one-sided on the border."""
    if 0 < index < n - 1:
        return difference / (2.0 * step)
    return difference / step


@njit(cache=True, error_model="numpy", inline="always")
def node_gradient(field, i, j, k, step0, step1, step2):  # pragma: no cover - compiled
    """Return ``np.gradient(field, step0, step1, step2)`` at node (i, j, k) as three floats.

    ``edge_order=1``: central differences ``(f[i+1] − f[i−1])/(2·step)`` inside,
    one-sided ``(f[i+1] − f[i])/step`` and ``(f[i] − f[i−1])/step`` on the
    border, with numpy's roundings (the same bits).
    """
    nx, ny, nz = field.shape
    if 0 < i < nx - 1 and 0 < j < ny - 1 and 0 < k < nz - 1:
        return interior_gradient(field, i, j, k, step0, step1, step2)
    # the neighbours clamped to the grid: no branch on a literal axis, so one
    # compiled body serves the three components
    i0, i1 = max(i - 1, 0), min(i + 1, nx - 1)
    j0, j1 = max(j - 1, 0), min(j + 1, ny - 1)
    k0, k1 = max(k - 1, 0), min(k + 1, nz - 1)
    return (
        _scaled_difference(field[i1, j, k] - field[i0, j, k], i, nx, step0),
        _scaled_difference(field[i, j1, k] - field[i, j0, k], j, ny, step1),
        _scaled_difference(field[i, j, k1] - field[i, j, k0], k, nz, step2),
    )
