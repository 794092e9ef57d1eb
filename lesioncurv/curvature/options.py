"""The curvature stage's options: vertex normals and transfer weighting.

The engine's tables of choices (:data:`NORMAL_RULES`, :data:`WEIGHTINGS`) and
their one rule (:class:`CurvatureOptions`) live here, below the engine:
:func:`~lesioncurv.curvature.curvatures` and
:func:`~lesioncurv.curvature.mesh_geometry` check their keyword arguments with
:func:`checked_options`, so a direct call and a configuration file obey the
same rule (and a rule the engine adds is a configuration choice at once).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lesioncurv.options import Options, choice, integer

__all__ = ["MAX_NORMAL_ITERATIONS", "NORMAL_RULES", "WEIGHTINGS", "CurvatureOptions"]

#: Vertex-normal rules (paper Sec. 2.5; docs/methods.md, "Vertex normals and
#: the normal/angle circularity").
NORMAL_RULES = ("tip", "angle", "area", "max")

#: Transfer weightings of Eq. 10 (docs/methods.md, "Transfer (Eq. 10) and the
#: weighting option").
WEIGHTINGS = ("paper", "area")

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


def checked_options(call: str, **values: Any) -> CurvatureOptions:
    """Return the :class:`CurvatureOptions` of an engine call's keyword arguments.

    Raises
    ------
    lesioncurv.errors.ConfigError
        (a ValueError) naming ``call`` (e.g. ``"curvatures()"``) and the key,
        on a value the configuration would refuse too.
    """
    return CurvatureOptions.from_mapping(values, where=call)
