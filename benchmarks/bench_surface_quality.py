"""Surface quality on real and phantom masks: does every mode's surface match its mask?

For every surface mode and every lesion (label) of a set of masks, against the
``raw`` marching-cubes mesh of the same label (the mask's own topology):

- failures — ``surface_from_mask`` raised;
- extra sheets — the mesh has more closed sheets than the raw mesh;
- χ changes — its Euler characteristic differs from the raw mesh's;
- slivers — lesions with a triangle of area below 1e-3 × the median edge²;
- mirror — the largest relative volume or area difference between the mask
  and its mirror images: the array flipped (``labels[::-1]``, same affine) and
  the world reflected (affine ``diag(-1, 1, 1) @ A``). An array flip is an
  isometry only where the affine's columns are orthogonal: a float32 oblique
  affine leaves ~1e-9 in the area;
- volume — the largest |V / V_voxels − 1| over the lesions (%), and the same
  against the raw mesh's volume;
- fragments — lesions where detached fragments of the smoothed mesh (small
  outward sheets beyond the raw mesh's, e.g. a spicule tip cut off at a neck)
  were dropped to keep the topology;
- fallbacks — lesions where a component had to be meshed with less
  smoothing, unsmoothed or raw to keep the mask's topology.

Masks: the bundled phantoms, the PyRadiomics test masks, a small synthetic
cohort (drawn here with ``phantoms.cohort``) and, with ``--lidc DIR``, the
masks of a ``lesioncurv lidc export`` folder (use only development patients).
Run from the repository root::

    python benchmarks/bench_surface_quality.py                 # all modes, ~2 min
    python benchmarks/bench_surface_quality.py --modes sdf_gauss_detail --lidc lidc_dev/ \
        --lidc-limit 400 --cohort-per-class 0
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sparse
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lesioncurv import SURFACE_MODES, read_mask, surface_from_mask  # noqa: E402

SLIVER_FRACTION = 1e-3


def topology(vertices: np.ndarray, faces: np.ndarray) -> tuple[int, int]:
    """Return (closed sheets, Euler characteristic) of a closed mesh."""
    n = len(vertices)
    graph = sparse.coo_matrix(
        (np.ones(faces.size), (faces.reshape(-1), np.roll(faces, 1, axis=1).reshape(-1))),
        shape=(n, n),
    )
    _, component = connected_components(graph, directed=False)
    sheets = len(np.unique(component[faces[:, 0]]))
    return sheets, int(n - len(faces) * 3 // 2 + len(faces))


def volume_and_area(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, float]:
    centred = vertices - vertices.mean(axis=0)
    a, b, c = (centred[faces[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0), float(
        0.5 * np.linalg.norm(cross, axis=1).sum()
    )


def has_sliver(vertices: np.ndarray, faces: np.ndarray) -> bool:
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    edge2 = np.concatenate([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)])
    return bool(areas.min() < SLIVER_FRACTION * np.median(edge2))


@dataclass
class Tally:
    lesions: int = 0
    failures: list[str] = field(default_factory=list)
    extra_sheets: int = 0
    chi_changes: int = 0
    slivers: int = 0
    fragments: int = 0
    fallbacks: int = 0
    mirror: dict[str, float] = field(default_factory=lambda: {"flip": 0.0, "reflect": 0.0})
    volume_vs_voxels: float = 0.0
    volume_vs_raw: float = 0.0
    seconds: float = 0.0


def tally_mode(mode: str, masks: Iterable[Path], tally: Tally) -> None:
    for path in masks:
        mask = read_mask(path)
        # Two mirror images: the array flipped (a reflection in index space, an
        # isometry only where the affine's columns are orthogonal) and the world
        # reflected (x → −x), which is exact whatever the affine.
        flipped = read_mask(mask.labels[::-1].copy(), affine=mask.affine)
        reflected = read_mask(mask.labels, affine=np.diag([-1.0, 1.0, 1.0, 1.0]) @ mask.affine)
        started = time.perf_counter()
        try:
            surfaces = surface_from_mask(mask, mode=mode)
            mirrors = [surface_from_mask(m, mode=mode) for m in (flipped, reflected)]
        except Exception as error:  # a benchmark counts failures, whatever they are
            tally.failures.append(f"{path.name}: {type(error).__name__}: {error}"[:200])
            continue
        tally.seconds += time.perf_counter() - started
        raw = {s.label: s for s in surface_from_mask(mask, mode="raw")}
        voxel_volume = float(np.prod(mask.spacing))
        for surface, *twins in zip(surfaces, *mirrors, strict=True):
            tally.lesions += 1
            reference = raw[surface.label]
            sheets, chi = topology(surface.vertices, surface.faces)
            raw_sheets, raw_chi = topology(reference.vertices, reference.faces)
            tally.extra_sheets += sheets > raw_sheets
            tally.chi_changes += chi != raw_chi
            tally.slivers += has_sliver(surface.vertices, surface.faces)
            tally.fragments += bool(surface.info.get("fragments_removed"))
            tally.fallbacks += bool(surface.info.get("topology_fallbacks"))
            volume, area = volume_and_area(surface.vertices, surface.faces)
            for twin, kind in zip(twins, ("flip", "reflect"), strict=True):
                twin_volume, twin_area = volume_and_area(twin.vertices, twin.faces)
                difference = max(abs(twin_volume / volume - 1), abs(twin_area / area - 1))
                tally.mirror[kind] = max(tally.mirror[kind], difference)
            voxels = float(np.count_nonzero(surface.region)) * voxel_volume
            raw_volume, _ = volume_and_area(reference.vertices, reference.faces)
            tally.volume_vs_voxels = max(tally.volume_vs_voxels, abs(volume / voxels - 1))
            tally.volume_vs_raw = max(tally.volume_vs_raw, abs(volume / raw_volume - 1))


def mask_sets(lidc: Path | None, cohort_per_class: int, lidc_limit: int) -> dict[str, list[Path]]:
    sets = {
        "phantoms": sorted((ROOT / "phantoms" / "data").glob("*.nii.gz")),
        "pyradiomics": sorted((ROOT / "tests" / "data" / "pyradiomics").glob("*label*.nrrd")),
    }
    if cohort_per_class:
        from phantoms.cohort import write_cohort

        folder = Path(tempfile.mkdtemp(prefix="lesioncurv-quality-"))
        write_cohort(folder, n_per_class=cohort_per_class, seed=11, images=False)
        sets["cohort"] = sorted((folder / "masks").glob("*.nii.gz"))
    if lidc is not None:
        with (lidc / "cases.csv").open(newline="") as stream:
            rows = list(csv.DictReader(stream))
        # Every k-th annotation, so a limit still spans the patients.
        step = max(1, len(rows) // lidc_limit) if lidc_limit else 1
        sets["lidc"] = [lidc / row["Mask"] for row in rows[::step]]
    return sets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--modes", default=",".join(SURFACE_MODES), help="comma-separated")
    parser.add_argument("--lidc", type=Path, help="folder of a `lesioncurv lidc export`")
    parser.add_argument("--cohort-per-class", type=int, default=4)
    parser.add_argument(
        "--lidc-limit", type=int, default=0, help="about this many LIDC masks, evenly spread"
    )
    args = parser.parse_args()
    sets = mask_sets(args.lidc, args.cohort_per_class, args.lidc_limit)
    print(
        "| masks | mode | lesions | failures | extra sheets | χ changes | slivers | fragments "
        "| fallbacks | mirror ΔV, ΔA: flip / reflect | max ΔV vs voxels | max ΔV vs raw "
        "| time (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for set_name, masks in sets.items():
        for mode in args.modes.split(","):
            tally = Tally()
            tally_mode(mode, masks, tally)
            print(
                f"| {set_name} | {mode} | {tally.lesions} | {len(tally.failures)} | "
                f"{tally.extra_sheets} | {tally.chi_changes} | {tally.slivers} | "
                f"{tally.fragments} | {tally.fallbacks} | "
                f"{tally.mirror['flip']:.0e} / {tally.mirror['reflect']:.0e} | "
                f"{100 * tally.volume_vs_voxels:.2f}% | "
                f"{100 * tally.volume_vs_raw:.2f}% | {tally.seconds:.1f} |",
                flush=True,
            )
            for failure in tally.failures[:3]:
                print(f"|  | failure: {failure} |")


if __name__ == "__main__":
    main()
