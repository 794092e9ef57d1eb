"""The warm-up of a fresh worker: one tiny extraction before the first case.

Loading the compiled (numba) curvature kernels takes a good part of a second.
A worker pays it here, once, after it has loaded the case function and before
it reports ready, so it counts neither towards the first case's ``elapsed_s``
nor against its time limit (and the parent does not watch memory while a
worker starts).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["warm_up"]


def warm_up(case_function: Callable[..., Any] | None, config: Mapping[str, Any] | None) -> None:
    """Run the default extractor once on a cube of 27 voxels; nothing for other case functions.

    A failure is reported on stderr and otherwise ignored: the warm-up is only
    an optimisation, and the real cases will show any real problem.
    """
    if case_function is not None:
        return
    try:
        import numpy as np

        from lesioncurv.read import Mask
        from lesioncurv.rows import extract

        labels = np.zeros((7, 7, 7), dtype=np.uint8)
        labels[2:5, 2:5, 2:5] = 1
        extract(Mask(labels, np.eye(4), "<worker warm-up>"), config=config)
    except Exception as error:
        print(f"lesioncurv batch worker: warm-up failed ({error!r})", file=sys.stderr)
