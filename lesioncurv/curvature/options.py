"""The curvature stage's options: vertex normals and transfer weighting.

The choices are the engine's own tables (:data:`~lesioncurv.curvature.geometry.NORMAL_RULES`,
:data:`~lesioncurv.curvature.methods.WEIGHTINGS`), so a rule the engine adds is
a configuration choice at once.
"""

from __future__ import annotations

from dataclasses import dataclass

from lesioncurv.curvature.geometry import NORMAL_RULES
from lesioncurv.curvature.methods import WEIGHTINGS
from lesioncurv.options import Options, choice, integer

__all__ = ["MAX_NORMAL_ITERATIONS", "CurvatureOptions"]

#: Most re-averagings of the tip-angle normals (docs/methods.md, "Vertex
#: normals and the normal/angle circularity"). Each is one more pass over the
#: faces: 100 is far beyond any use and keeps a typo such as 1e9 from running
#: for days.
MAX_NORMAL_ITERATIONS = 100


@dataclass(frozen=True)
class CurvatureOptions(Options):
    """How :func:`~lesioncurv.curvature.curvatures` builds normals and weights the transfer."""

    normals: str = choice(
        "tip",
        NORMAL_RULES,
        "vertex-normal rule: tip (the paper's tip-angle normal, iterated), angle, area or max",
    )
    weighting: str = choice(
        "area",
        WEIGHTINGS,
        "transfer weighting of Eq. 10: paper (φ') or area (φ'·A_t, the default: best on the "
        "anisotropic phantoms, docs/surfaces.md)",
    )
    normal_iterations: int = integer(
        1,
        f"re-averagings of the tip-angle normals, 0-{MAX_NORMAL_ITERATIONS} (0 = the angle "
        "normal; the other rules ignore it)",
        minimum=0,
        maximum=MAX_NORMAL_ITERATIONS,
    )
