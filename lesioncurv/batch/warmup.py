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

When the curvature kernels are not cached yet, the warm-up compiles on two
cores: a helper process compiles the curvature kernels (meshing the cube's
raw surface for them) while this process compiles the surface modes'
kernels; then the cube is extracted once more, loading the helper's work from
the cache.

Used by a batch worker before it reports ready (the first worker of a local
batch starts alone, so the others load what it compiled), by ``lesioncurv
extract`` in its own process when the cache is empty, and by the
``lesioncurv warmup`` command (container builds).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["kernels_cached", "warm_up", "warm_up_config", "warm_up_configs"]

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

        warm = warm_up_config(config)
        with CompileNotice(on_compile or (lambda: None)):
            if not kernels_cached():
                _compile_on_two_cores(warm)
            extract(_cube_mask(), config=warm)
    except Exception as error:
        print(f"lesioncurv: warm-up failed ({error!r})", file=sys.stderr)
        return False
    return True


def kernels_cached() -> bool:
    """Return whether the curvature kernels were compiled on this machine before.

    A look for the cache index of the largest kernel (numba names it after
    the source line, so an edited kernel file counts as not cached); anything
    unexpected counts as cached, which only means compiling in one process.
    """
    try:
        from lesioncurv.curvature import _kernels

        kernel: Any = _kernels.face_and_vertex_curvatures
        return bool(os.path.exists(kernel._cache._cache_file._index_path))
    except Exception:  # pragma: no cover - another numba's cache layout
        return True


def _compile_on_two_cores(warm: Mapping[str, Any]) -> None:
    """Compile the curvature kernels in a helper process while this one compiles the surface
    modes' kernels on the cube; return when both are done (the helper's are then cached)."""
    from lesioncurv.config import load_config
    from lesioncurv.lesions import SHAPE_MODE, configured_surfaces

    helper = subprocess.Popen(
        [sys.executable, "-c", _HELPER.format(path=list(sys.path)), json.dumps(warm)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        config = load_config(warm)
        cube = _cube_mask()
        for mode, options in [(SHAPE_MODE, {})] + [
            (entry["mode"], entry["options"]) for entry in config["surfaces"]
        ]:
            configured_surfaces(cube, None, config, mode, options)
    finally:
        helper.wait()


# The helper is started like a batch worker (``python -c``, the same sys.path).
_HELPER = (
    "import sys; sys.path[:0] = {path!r}; "
    "from lesioncurv.batch.warmup import _compile_curvature; _compile_curvature(sys.argv[1])"
)


def _compile_curvature(warm_json: str) -> None:
    """The helper's work: the curvatures (and mesh checks) of the cube's raw surface."""
    from lesioncurv.config import load_config
    from lesioncurv.lesions import SHAPE_MODE, configured_curvatures, curvature_methods
    from lesioncurv.surface import surface_from_mask

    config = load_config(json.loads(warm_json))
    # validate=False: the surface checks' kernels are the other process's work
    for surface in surface_from_mask(_cube_mask(), mode=SHAPE_MODE, validate=False):
        configured_curvatures(surface, config, methods=curvature_methods(config))
