"""The warm-up: one tiny extraction that compiles (or loads) the kernels a configuration uses.

numba compiles a kernel on its first call, for the argument types of that
call, and keeps it in its cache. A warm-up extracts a cube of 27 thick-slice voxels with
the configuration's surface modes, normal rule, weighting and curvature
methods, so exactly those kernels are compiled (an empty cache) or loaded (a
warm one) before any real case.

It never runs the user's options themselves: every surface mode runs with its
default options and the normal is refined at most once. So its cost is small
and bounded whatever the configuration (``normal_iterations: 100`` or a tiny
``fine_spacing_mm`` cost their time and memory in the cases, under
``case_timeout`` and ``memory_limit``, not here), while the kernels and their
argument types are the ones the cases use.

Used by a batch worker before it reports ready (the first worker of a local
batch starts alone, so the others load what it compiled), and by the
``lesioncurv warmup`` command (container builds).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["warm_up", "warm_up_config", "warm_up_configs"]

#: Configuration keys whose values decide which kernels run; all others take their defaults.
_KERNEL_KEYS = ("components", "normals", "weighting", "methods", "directions")


def warm_up_config(config: Mapping[str, Any] | None) -> dict[str, Any]:
    """Return the warm-up's configuration for ``config``: the same surface modes, normal
    rule, weighting and methods, every mode's options at their defaults, at most one
    normal refinement."""
    from lesioncurv.config import load_config

    full = load_config(config)
    warm: dict[str, Any] = {key: full[key] for key in _KERNEL_KEYS}
    warm["surfaces"] = [{"name": s["name"], "mode": s["mode"]} for s in full["surfaces"]]
    warm["normal_iterations"] = min(int(full["normal_iterations"]), 1)
    return warm


def warm_up_configs() -> list[dict[str, Any]]:
    """Return warm-up configurations that together use every surface mode, normal rule,
    weighting and curvature method (``lesioncurv warmup --all``; the default methods
    are all of them)."""
    from lesioncurv.curvature import WEIGHTINGS
    from lesioncurv.curvature.geometry import NORMAL_RULES
    from lesioncurv.surface import SURFACE_MODES

    surfaces = [{"name": name, "mode": name} for name in SURFACE_MODES]
    return [
        {
            "surfaces": surfaces if number == 0 else surfaces[:1],
            "normals": normals,
            "weighting": WEIGHTINGS[number % len(WEIGHTINGS)],
            "normal_iterations": 1,
        }
        for number, normals in enumerate(NORMAL_RULES)
    ]


def _cube_mask() -> Any:
    """Return the warm-up mask: a 3 × 3 × 3 cube of label 1 in a 7³ grid of
    1 × 1 × 2.5 mm voxels (thick slices, so the level-set modes refine an axis)."""
    import numpy as np

    from lesioncurv.read import Mask

    labels = np.zeros((7, 7, 7), dtype=np.uint8)
    labels[2:5, 2:5, 2:5] = 1
    return Mask(labels, np.diag([1.0, 1.0, 2.5, 1.0]), "<warm-up>")


def warm_up(
    case_function: Callable[..., Any] | None,
    config: Mapping[str, Any] | None,
    *,
    on_compile: Callable[[], None] | None = None,
) -> bool:
    """Return whether the default extractor ran once on a cube of 27 voxels with
    :func:`warm_up_config` (True, and nothing done, for other case functions).

    ``on_compile`` is called once if a kernel has to be compiled (not loaded
    from the cache). A failure is reported on stderr and otherwise ignored:
    the warm-up is only an optimisation, and the real cases will show any real
    problem.
    """
    if case_function is not None:
        return True
    from lesioncurv.kernel_cache import CompileNotice

    try:
        from lesioncurv.rows import extract

        with CompileNotice(on_compile or (lambda: None)):
            extract(_cube_mask(), config=warm_up_config(config))
    except Exception as error:
        print(f"lesioncurv: warm-up failed ({error!r})", file=sys.stderr)
        return False
    return True
