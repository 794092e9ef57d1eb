"""Screenshot of the napari plugin: the spiculated phantom's surface coloured by H·R_eq.

Writes docs/figures/napari_spiculated.png (the README's picture): the whole
napari window, with the "Lesion curvature" widget and its table of the row's
values, the surface of ``phantoms/data/spiculated_aniso.nii.gz`` coloured by
triangular H·R_eq over the mask's voxels, and the colour bar. Needs the
``napari`` extra and a screen; on a machine without one, run it on a virtual
screen::

    pip install ".[napari]"
    xvfb-run -a -s "-screen 0 1600x1000x24" python examples/napari_screenshot.py
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PHANTOM = ROOT / "phantoms" / "data" / "spiculated_aniso.nii.gz"
OUTPUT = ROOT / "docs" / "figures" / "napari_spiculated.png"
#: Window size (width, height) in pixels: the committed picture's size.
WINDOW_SIZE = (1400, 900)
#: Camera: a slightly oblique view (degrees) that shows the spicules beside the body.
CAMERA_ANGLES = (0.0, 35.0, 120.0)
CAMERA_ZOOM = 1.3


def screenshot(viewer: Any = None, *, window_size: tuple[int, int] = WINDOW_SIZE) -> np.ndarray:
    """Return the RGBA screenshot of the viewer showing the spiculated phantom by H·R_eq.

    ``viewer`` None opens a new one (and closes it afterwards).
    """
    from qtpy.QtWidgets import QApplication

    import lesioncurv.napari

    own = viewer is None
    viewer = lesioncurv.napari.view(PHANTOM, quantity="H_norm", viewer=viewer)
    try:
        viewer.window.resize(*window_size)
        QApplication.processEvents()  # lay out the docked widget before fitting the view
        viewer.reset_view()
        # napari 0.9 moved the camera to viewer.scene; older versions have viewer.camera.
        camera = viewer.scene.camera if hasattr(viewer, "scene") else viewer.camera
        camera.angles = CAMERA_ANGLES
        camera.zoom *= CAMERA_ZOOM
        QApplication.processEvents()
        return np.asarray(viewer.screenshot(canvas_only=False, flash=False))
    finally:
        if own:
            viewer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=OUTPUT)
    args = parser.parse_args()
    from PIL import Image

    image = screenshot()
    Image.fromarray(image[..., :3]).save(args.output, optimize=True)
    print(f"wrote {args.output} ({image.shape[1]} x {image.shape[0]} pixels)")


if __name__ == "__main__":
    main()
