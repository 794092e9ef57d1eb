"""Regenerate the committed phantoms: ``python -m phantoms.make_bundled [--out DIR] [--check]``.

``--check`` renders every bundled phantom and compares it with the committed
file (labels and affine after reading back); exit status 1 on any difference.
"""

from __future__ import annotations

import argparse
import sys

import nibabel as nib
import numpy as np

from phantoms.bundled import bundled_names, bundled_path, render_bundled, write_bundled
from phantoms.io import LPS_TO_RAS


def _matches_committed(name: str) -> bool:
    fresh = render_bundled(name)
    image = nib.load(str(bundled_path(name)))
    assert isinstance(image, nib.Nifti1Image)
    labels = np.asarray(image.dataobj)
    affine = LPS_TO_RAS @ image.affine
    return bool(
        labels.shape == fresh.labels.shape
        and np.array_equal(labels, fresh.labels)
        and np.allclose(affine, fresh.affine, rtol=0, atol=1e-5)
    )


def main(argv: list[str] | None = None) -> int:
    """Return the exit status after writing (or checking) the bundled phantoms."""
    parser = argparse.ArgumentParser(prog="python -m phantoms.make_bundled", description=__doc__)
    parser.add_argument("--out", default=None, help="output folder (default: phantoms/data)")
    parser.add_argument("--check", action="store_true", help="compare with the committed files")
    args = parser.parse_args(argv)
    if args.check:
        bad = [name for name in bundled_names() if not _matches_committed(name)]
        for name in bad:
            print(f"differs: {bundled_path(name)}", file=sys.stderr)
        return 1 if bad else 0
    for path in write_bundled(args.out):
        print(f"{path}  {path.stat().st_size / 1024:.1f} KiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
