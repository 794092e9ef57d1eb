"""Benchmark: ``extract`` from the file, all methods, on clinical-size volumes (issue 3).

Cases:

- ``lung1``: PyRadiomics' lung1 mask, 512 × 512 × 48 voxels of 0.57 × 0.57 × 5 mm,
  one lesion of 837 voxels (tests/data/pyradiomics/lung1_label.nrrd).
- ``synthetic``: a 512 × 512 × 61 mask at 0.7 × 0.7 × 2.5 mm holding one
  lobulated lesion of about 25,000 voxels (the size of a case kept aside),
  written as gzip NRRD like lung1.

PyRadiomics' shape-only extraction from files takes 1.5 s (lung1) and 2.4 s (the
25,000-voxel case) on this machine (measured by the issue's author; PyRadiomics
cannot be installed on Python 3.11 here). The target is ≤ 0.1× of those.

Run: ``python benchmarks/bench_extract.py [--repeats 7] [--config CONFIG]``. Prints
the median wall time of ``extract(path)`` (every method) and of its stages, and
the ratio to PyRadiomics' time. ``--config`` is a YAML/JSON file, or ``default``
(the default configuration: the ``raw`` surface only), or a comma-separated list
of surface modes, e.g. ``raw,sdf_gauss_spicules`` (multi-scale rows; the
``surface`` and ``curvature`` columns then sum over the surfaces). The CPU time
of ``extract`` (this process, all threads) is printed beside the wall time, a
view that depends less on the machine's load.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import SimpleITK as sitk

from lesioncurv import extract, read_mask, surface_from_mask
from lesioncurv.config import load_config
from lesioncurv.curvature import curvatures

ROOT = Path(__file__).resolve().parents[1]
PYRADIOMICS_SECONDS = {"lung1": 1.5, "synthetic": 2.4}


def synthetic_mask(path: Path, *, target_voxels: int = 25_000) -> int:
    """Write the synthetic 512 × 512 × 61 case; return its voxel count."""
    spacing = np.array([0.7, 0.7, 2.5])
    shape = (512, 512, 61)  # (i, j, k)
    # A lobulated body: an ellipsoid plus three lobes, scaled to ~target_voxels.
    scale = (target_voxels * np.prod(spacing) / (4 / 3 * np.pi * 1.3 * 1.0 * 0.8)) ** (1 / 3)
    centre = np.array(shape) * spacing / 2 + 0.3
    i, j, k = np.ogrid[: shape[0], : shape[1], : shape[2]]
    x, y, z = (i * spacing[0] - centre[0], j * spacing[1] - centre[1], k * spacing[2] - centre[2])
    inside = (x / (1.3 * scale)) ** 2 + (y / scale) ** 2 + (z / (0.8 * scale)) ** 2 <= 1
    for dx, dy, dz in ((0.9, 0.3, 0.2), (-0.4, 0.8, -0.3), (0.1, -0.7, 0.5)):
        lobe = (x - dx * scale) ** 2 + (y - dy * scale) ** 2 + (z - dz * scale) ** 2
        inside |= lobe <= (0.45 * scale) ** 2
    labels = inside.astype(np.uint8)
    image = sitk.GetImageFromArray(np.ascontiguousarray(labels.transpose(2, 1, 0)))
    image.SetSpacing(tuple(float(s) for s in spacing))
    sitk.WriteImage(image, str(path), useCompression=True)
    return int(labels.sum())


def median_seconds(function, repeats: int) -> float:
    return median_wall_and_cpu(function, repeats)[0]


def median_wall_and_cpu(function, repeats: int) -> tuple[float, float]:
    """Return the median wall and CPU (process) seconds of ``function()`` after a warm-up."""
    function()  # warm-up: imports, JIT caches, file cache
    wall, cpu = [], []
    for _ in range(repeats):
        started, started_cpu = time.perf_counter(), time.process_time()
        function()
        wall.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
    return statistics.median(wall), statistics.median(cpu)


def resolve_config(value: str) -> dict:
    """Return the extraction configuration named by ``--config`` (see the module docstring)."""
    if value == "default":
        return load_config(None)
    if Path(value).exists():
        return load_config(value)
    modes = [mode.strip() for mode in value.split(",") if mode.strip()]
    return load_config({"surfaces": [{"name": mode, "mode": mode} for mode in modes]})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument(
        "--config",
        default="default",
        help="YAML/JSON file, 'default', or comma-separated surface modes (raw,sdf_gauss_spicules)",
    )
    args = parser.parse_args()
    config = resolve_config(args.config)
    surfaces = [(scale["mode"], scale["options"]) for scale in config["surfaces"]]
    with tempfile.TemporaryDirectory() as folder:
        synthetic = Path(folder) / "synthetic_512x512x61.nrrd"
        voxels = synthetic_mask(synthetic)
        cases = {
            "lung1": ROOT / "tests" / "data" / "pyradiomics" / "lung1_label.nrrd",
            "synthetic": synthetic,
        }
        print(f"synthetic lesion: {voxels} voxels")
        print(f"surfaces: {', '.join(mode for mode, _ in surfaces)}; load {os.getloadavg()}")
        print(
            f"{'case':10s} {'read':>8s} {'surface':>8s} {'curvature':>9s} {'extract':>8s} "
            f"{'(CPU)':>8s} {'PyRadiomics':>11s} {'ratio':>6s}"
        )
        for name, path in cases.items():
            mask = read_mask(path)
            meshes = [surface_from_mask(mask, mode=m, options=o)[0] for m, o in surfaces]
            read_s = median_seconds(lambda p=path: read_mask(p), args.repeats)
            surface_s = sum(
                median_seconds(
                    lambda m=mask, mode=mode, o=o: surface_from_mask(m, mode=mode, options=o),
                    args.repeats,
                )
                for mode, o in surfaces
            )
            curvature_s = sum(
                median_seconds(lambda s=s: curvatures(s.vertices, s.faces), args.repeats)
                for s in meshes
            )
            extract_s, extract_cpu = median_wall_and_cpu(
                lambda p=path: extract(p, config=config), args.repeats
            )
            ratio = extract_s / PYRADIOMICS_SECONDS[name]
            faces = " + ".join(str(len(s.faces)) for s in meshes)
            print(
                f"{name:10s} {read_s:8.3f} {surface_s:8.3f} {curvature_s:9.3f} {extract_s:8.3f} "
                f"{extract_cpu:8.3f} {PYRADIOMICS_SECONDS[name]:11.1f} {ratio:6.3f}   "
                f"({faces} faces)"
            )


if __name__ == "__main__":
    main()
