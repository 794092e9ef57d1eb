"""The ``lesioncurv`` command (also ``python -m lesioncurv``).

Sub-commands: ``extract`` (masks → CSV), ``batch`` (a PyRadiomics-style cases
CSV → CSV, parallel, resumable), ``mesh`` (surface with curvature fields for
VTK/ParaView/3D Slicer), ``phantom`` (analytic phantoms as NIfTI), ``config``
(print the default configuration), ``report`` (pictures), ``warmup`` (compile
the kernels into the cache, e.g. while building a container).

Exit status: 0 only when every case succeeded; 1 when some case failed (its
error row says why); 2 for bad command-line usage or an unusable
configuration; 130 after Ctrl-C (the output so far is kept; re-running
resumes).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lesioncurv._version import __version__
from lesioncurv.errors import LesioncurvError

__all__ = ["main"]

EXIT_OK = 0
EXIT_CASES_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

#: ``extract`` of at most this many masks runs them in its own process (no worker
#: start, no warm-up) unless --jobs, --case-timeout or --memory-limit asks for workers.
IN_PROCESS_MAX_MASKS = 8


def _size(text: str) -> int:
    """Parse a memory size such as ``2G``, ``512M`` or ``1073741824`` into bytes."""
    units = {"K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}
    text = text.strip().upper().removesuffix("B").removesuffix("I")
    factor = units.get(text[-1:], 1)
    number = text[:-1] if text[-1:] in units else text
    try:
        value = float(number) * factor
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a memory size: {text!r} (try 4G or 512M)") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"memory size must be positive: {text!r}")
    return int(value)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1: {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0: {text!r}")
    return value


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", required=True, help="output CSV (one row per lesion)")
    parser.add_argument("--config", help="YAML or JSON configuration (see `lesioncurv config`)")
    parser.add_argument(
        "--jobs", type=_positive_int, default=None, help="worker processes (default: all cores)"
    )
    parser.add_argument(
        "--case-timeout",
        type=_positive_float,
        default=None,
        metavar="SECONDS",
        help="a case running longer becomes an error row",
    )
    parser.add_argument(
        "--memory-limit",
        type=_size,
        default=None,
        metavar="SIZE",
        help="per-worker memory limit such as 4G; a case exceeding it becomes an error row",
    )
    parser.add_argument(
        "--no-resume",
        action="store_true",
        help="start afresh instead of skipping cases already in the output",
    )
    parser.add_argument("--log-file", help="append a line per case (and tracebacks) here")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lesioncurv",
        description="Curvature spectra and descriptors of segmented lesions, one CSV row each.",
    )
    parser.add_argument("--version", action="version", version=f"lesioncurv {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    extract = commands.add_parser(
        "extract",
        help="masks -> features CSV",
        description="Extract shape features and curvature descriptors of every lesion of masks.",
    )
    extract.add_argument(
        "masks", nargs="+", metavar="MASK", help="NIfTI/NRRD/MHA file or DICOM folder"
    )
    extract.add_argument("--label", type=_positive_int, default=None, help="only this label")
    _add_run_options(extract)

    batch = commands.add_parser(
        "batch",
        help="cases CSV (PyRadiomics format) -> features CSV",
        description=(
            "Run every case of a PyRadiomics-style batch CSV (columns Image, Mask, optional "
            "Label; other columns are copied to the output). Relative paths resolve against "
            "the CSV's folder. Re-running the same command resumes after an interruption."
        ),
    )
    batch.add_argument("cases", help="cases CSV")
    batch.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing dask.distributed scheduler (tcp://host:8786)",
    )
    _add_run_options(batch)

    mesh = commands.add_parser(
        "mesh",
        help="write a lesion surface with per-vertex curvature",
        description=(
            "Write the surface of one lesion with every per-vertex curvature as point data, in "
            "world coordinates (LPS, mm), for VTK, ParaView or 3D Slicer."
        ),
    )
    mesh.add_argument("mask", metavar="MASK")
    mesh.add_argument("-o", "--output", required=True, help="output .vtk, .vtp or .ply")
    mesh.add_argument(
        "--label", type=_positive_int, default=None, help="label (default: the only one)"
    )
    mesh.add_argument(
        "--component",
        type=_positive_int,
        default=None,
        help="connected component number (1 = largest); default: the whole label",
    )
    mesh.add_argument(
        "--mode", default=None, help="surface mode (default: the configuration's first)"
    )
    mesh.add_argument("--config", help="YAML or JSON configuration")

    phantom = commands.add_parser(
        "phantom",
        help="write analytic phantoms as NIfTI",
        description="Write analytic phantoms (masks with known curvature) as NIfTI files.",
    )
    kinds = phantom.add_subparsers(dest="kind", metavar="KIND", required=True)
    for name, text in (
        ("sphere", "a ball"),
        ("ellipsoid", "an ellipsoid"),
        ("torus", "a torus"),
    ):
        shape = kinds.add_parser(name, help=f"{text} at any spacing")
        shape.add_argument("-o", "--output", required=True, help="output .nii.gz")
        shape.add_argument(
            "--spacing",
            type=_positive_float,
            nargs=3,
            default=[1.0, 1.0, 1.0],
            metavar=("I", "J", "K"),
        )
        shape.add_argument("--oblique", action="store_true", help="tilt the grid (oblique axes)")
        if name == "sphere":
            shape.add_argument("--radius", type=_positive_float, default=10.0, help="mm")
        elif name == "ellipsoid":
            shape.add_argument(
                "--semi-axes",
                type=_positive_float,
                nargs=3,
                default=[12.0, 8.0, 6.0],
                metavar=("A", "B", "C"),
            )
        else:
            shape.add_argument("--major-radius", type=_positive_float, default=10.0, help="mm")
            shape.add_argument("--minor-radius", type=_positive_float, default=4.0, help="mm")
    bundled = kinds.add_parser("bundled", help="(re)write the phantoms bundled with lesioncurv")
    bundled.add_argument("-o", "--output", required=True, help="output folder")
    cohort = kinds.add_parser(
        "cohort",
        help="a lesion cohort (smooth, lobulated, spiculated) with a cases.csv",
        description=(
            "Write a synthetic lesion cohort at clinical anisotropic spacings with segmentation "
            "noise, and a PyRadiomics-style cases.csv with a class column."
        ),
    )
    cohort.add_argument("-o", "--output", required=True, help="output folder")
    cohort.add_argument("--n-per-class", type=_positive_int, default=20)
    cohort.add_argument("--classes", nargs="+", default=None, help="classes to draw (default: all)")
    cohort.add_argument("--seed", type=int, default=0)

    config = commands.add_parser(
        "config",
        help="print the default configuration (commented YAML)",
        description="Print the default configuration as YAML with a comment per key and every "
        "surface mode's options, or validate a given one and print it in full (exit status 2 "
        "and a message naming the file and key when it is invalid).",
    )
    config.add_argument("file", nargs="?", help="a configuration to validate and print in full")
    config.add_argument("-o", "--output", help="write to this file instead of stdout")

    report = commands.add_parser(
        "report",
        help="pictures of a lesion (MASK) or of a cohort (features CSV)",
        description="Render a lesion report (surface coloured by curvature, spectra, key values) "
        "from a mask, or descriptor distributions from a features CSV.",
    )
    report.add_argument("input", help="mask file, or a features CSV")
    report.add_argument("-o", "--output", required=True, help="output .png (or .html)")
    report.add_argument("--label", type=_positive_int, default=None)
    report.add_argument("--config", help="YAML or JSON configuration")
    report.add_argument("--columns", nargs="+", default=None, help="descriptors to plot (cohort)")

    warmup = commands.add_parser(
        "warmup",
        help="compile the kernels into the cache (container builds)",
        description="Compile (or load) the numba kernels a configuration uses, so that later "
        "runs on this machine start at once: run it once while building a container image or "
        "after installing on a cluster. The cache is beside the installed source, in "
        "NUMBA_CACHE_DIR when set, or in a per-user folder when the install is read-only.",
    )
    warmup.add_argument("--config", help="YAML or JSON configuration (default: the defaults)")
    warmup.add_argument(
        "--all",
        action="store_true",
        help="every surface mode, normal rule, weighting and method, whatever the configuration",
    )
    from lesioncurv.datasets import register_commands

    register_commands(commands, _COMMANDS)  # data-set adapters: `lesioncurv lidc ...`
    return parser


def _run_cases(
    cases: Any, args: argparse.Namespace, *, scheduler: str | None = None, in_process: bool = False
) -> int:
    from lesioncurv.batch import run_batch

    summary = run_batch(
        cases,
        args.output,
        config=args.config,
        jobs=args.jobs,
        scheduler=scheduler,
        case_timeout=args.case_timeout,
        memory_limit=args.memory_limit,
        resume=not args.no_resume,
        progress=False if args.quiet else None,
        log_file=args.log_file,
        in_process=in_process,
    )
    print(f"lesioncurv: {summary}", file=sys.stderr)
    return EXIT_OK if summary.all_ok else EXIT_CASES_FAILED


def _extract(args: argparse.Namespace) -> int:
    from lesioncurv.batch import Case, derive_case_id

    # The same ids a cases CSV listing these masks would give, so resuming works alike.
    cases = [
        Case(case_id=derive_case_id(number, mask), mask=str(mask), label=args.label)
        for number, mask in enumerate(args.masks, start=1)
    ]
    isolated = args.jobs is not None or args.case_timeout is not None
    isolated = isolated or args.memory_limit is not None or len(cases) > IN_PROCESS_MAX_MASKS
    return _run_cases(cases, args, in_process=not isolated)


def _batch(args: argparse.Namespace) -> int:
    from lesioncurv.batch import read_cases_csv

    return _run_cases(read_cases_csv(args.cases), args, scheduler=args.scheduler)


def _mesh(args: argparse.Namespace) -> int:
    from lesioncurv.config import load_config
    from lesioncurv.export import write_mesh
    from lesioncurv.rows import describe_lesions

    config = load_config(args.config)
    # Only the surface written is meshed: --mode, else the configuration's first.
    config = load_config(
        {
            **config,
            "surfaces": [args.mode or config["surfaces"][0]],
            "components": "split" if args.component else "merge",
        }
    )
    lesions = describe_lesions(args.mask, label=args.label, config=config)
    if args.component:
        lesions = [lesion for lesion in lesions if lesion.component == args.component]
    if len(lesions) != 1:
        found = ", ".join(f"label {lesion.label}" for lesion in lesions) or "none"
        raise LesioncurvError(
            f"{args.mask}: choose one lesion with --label/--component (found {found})"
        )
    written = lesions[0].surfaces[0]
    surface, fields = written.surface, written.fields
    if surface is None:
        raise LesioncurvError(
            f"{args.mask}: surface mode {written.mode!r} gave no surface for this lesion"
        )
    write_mesh(args.output, surface.vertices, surface.faces, point_data=fields)
    print(
        f"lesioncurv: label {surface.label}: {len(surface.vertices)} vertices, "
        f"{len(surface.faces)} faces, {len(fields)} point fields -> {args.output}",
        file=sys.stderr,
    )
    return EXIT_OK


def _phantom(args: argparse.Namespace) -> int:
    from lesioncurv.phantom_commands import run_phantom_command

    for path in run_phantom_command(args):
        print(path)
    return EXIT_OK


def _config(args: argparse.Namespace) -> int:
    from lesioncurv.config import config_to_yaml, load_config

    text = config_to_yaml(load_config(args.file))
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return EXIT_OK


def _report(args: argparse.Namespace) -> int:
    from lesioncurv.report import write_report

    write_report(
        args.input, args.output, label=args.label, config=args.config, columns=args.columns
    )
    print(f"lesioncurv: report -> {args.output}", file=sys.stderr)
    return EXIT_OK


def _warmup(args: argparse.Namespace) -> int:
    import os
    import time

    from lesioncurv.batch.warmup import warm_up, warm_up_configs
    from lesioncurv.config import load_config
    from lesioncurv.kernel_cache import announce_compiling

    started = time.perf_counter()
    configs = warm_up_configs() if args.all else [load_config(args.config)]
    if not all([warm_up(None, config, on_compile=announce_compiling) for config in configs]):
        return EXIT_CASES_FAILED
    where = os.environ.get("NUMBA_CACHE_DIR") or "__pycache__ beside the installed source"
    print(
        f"lesioncurv: kernels ready in {time.perf_counter() - started:.1f} s (cache: {where})",
        file=sys.stderr,
    )
    return EXIT_OK


_COMMANDS = {
    "extract": _extract,
    "batch": _batch,
    "mesh": _mesh,
    "phantom": _phantom,
    "config": _config,
    "report": _report,
    "warmup": _warmup,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Return the exit status of one ``lesioncurv`` command line."""
    from lesioncurv.errors import ConfigError

    args = _parser().parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except ConfigError as error:
        print(f"lesioncurv: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except LesioncurvError as error:
        print(f"lesioncurv: error: {error}", file=sys.stderr)
        return EXIT_CASES_FAILED
    except KeyboardInterrupt:
        print("lesioncurv: interrupted; re-run the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
