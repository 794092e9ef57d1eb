"""lesioncurv in napari: see a lesion's curvature where you look at its segmentation.

A napari plugin (its manifest is ``napari.yaml`` beside this file) with

- a reader for masks and images (NIfTI, NRRD, MHA, DICOM folders): a mask
  opens as a Labels layer, an intensity volume as an Image layer, both in
  world LPS millimetres;
- the "Lesion curvature" widget: a lesion's surface coloured by a curvature
  quantity, the key values of its CSV row, and saving the row and the mesh;
- a writer of Surface layers with their per-vertex values to .vtk/.vtp;

and :func:`view`, the same in one call from a notebook or a script.
Install with ``pip install "lesioncurv[napari]"``; ``import lesioncurv`` never
imports napari or Qt, and neither does importing this module (they are
imported when :func:`view` runs). See docs/napari.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lesioncurv.napari._layers import WORLD_AXES, display_name, image_layer, labels_layer

if TYPE_CHECKING:
    import napari

__all__ = ["WORLD_AXES", "view"]


def _image_layer_data(image: Any, mask: Any) -> tuple[Any, dict[str, Any], str]:
    from lesioncurv.errors import MaskGeometryError
    from lesioncurv.napari._reader import read_image
    from lesioncurv.read import read_geometry

    if isinstance(image, np.ndarray):
        if image.shape != mask.shape:
            raise MaskGeometryError(
                f"<array>: image array shape {image.shape} differs from the mask's {mask.shape}; "
                "an image array is shown on the mask's grid"
            )
        return image_layer(image, mask.affine, name="image")
    if isinstance(image, (str, Path)):
        values, affine, name = read_image(image)
        return image_layer(values, affine, name=display_name(name, "image"))
    # A SimpleITK or nibabel image object: its geometry as the reader sees it.
    _, affine, name = read_geometry(image)
    values = np.asarray(image.dataobj) if hasattr(image, "dataobj") else _sitk_values(image)
    return image_layer(values, affine, name=display_name(name, "image"))


def _sitk_values(image: Any) -> np.ndarray:
    import SimpleITK as sitk

    return sitk.GetArrayFromImage(image).transpose(2, 1, 0)


def view(
    mask: Any,
    image: Any = None,
    *,
    spacing: Any = None,
    affine: Any = None,
    label: int | None = None,
    surface: str | None = None,
    method: str = "triangular",
    quantity: str = "H_norm",
    config: Mapping[str, Any] | str | Path | None = None,
    viewer: napari.Viewer | None = None,
    show: bool = True,
) -> napari.Viewer:
    """Return a napari viewer showing a mask, its image and its lesions coloured by curvature.

    The mask opens as a Labels layer (and the image, if given, as an Image
    layer beneath it), the "Lesion curvature" widget is docked, and the
    chosen lesions are computed at once (in the calling thread, so the
    surfaces are there when this returns) and shown in 3-D.

    Parameters
    ----------
    mask : path, Mask, SimpleITK/nibabel image or ndarray
        Anything :func:`lesioncurv.read_mask` accepts; a numpy array needs
        ``spacing=`` or ``affine=``.
    image : path, SimpleITK/nibabel image or ndarray, optional
        The intensity image. An array is taken to lie on the mask's grid.
    spacing, affine : optional
        The geometry of a numpy ``mask`` (as in :func:`lesioncurv.read_mask`).
    label : int, optional
        The label to describe (default: every nonzero label).
    surface : str, optional
        A configured surface name or a surface mode (default: the
        configuration's first surface).
    method : str
        Curvature method (``triangular``, ``laplace_beltrami``, ...).
    quantity : str
        ``H``, ``G``, ``k1``, ``k2``, ``shape_index``, ``curvedness`` or
        ``H_norm`` (H·R_eq, the row's ``shape_r_eq``).
    config : mapping, path or None
        Extraction configuration (:func:`lesioncurv.load_config`).
    viewer : napari.Viewer, optional
        Add to this viewer instead of opening a new one.
    show : bool
        Show the new viewer's window.

    Raises
    ------
    LesioncurvError
        Unreadable mask or image, unknown choices, or an absent label.
    """
    import napari
    from napari.layers import Layer

    from lesioncurv.napari._widget import LesionCurvatureWidget
    from lesioncurv.read import read_mask

    mask = read_mask(mask, spacing=spacing, affine=affine)
    image_data = None if image is None else _image_layer_data(image, mask)
    viewer = viewer if viewer is not None else napari.Viewer(show=show)
    if image_data is not None:
        viewer.add_layer(Layer.create(*image_data))
    labels = viewer.add_layer(Layer.create(*labels_layer(mask)))
    # Faint voxels: in 3-D the surface shows through them, and they show where it lies.
    labels.opacity, labels.blending = 0.5, "additive"
    viewer.dims.axis_labels = WORLD_AXES
    widget = LesionCurvatureWidget(viewer, config=config)
    viewer.window.add_dock_widget(widget, name="Lesion curvature", area="right")
    widget.choose(layer=labels, label=label, surface=surface, method=method, quantity=quantity)
    widget.compute(block=True)
    return viewer
