"""Every shell command in README.md and docs/*.md runs and exits as the page says.

Docs drift when a command is changed in the code and not on the page (an output
column renamed, an option removed, a default changed). This test finds the
commands and runs them, so such a page fails here instead of in a user's hands.

What is a command
    Each line of a ```` ```bash ````/```` ```sh ```` block (backslash
    continuations joined, ``&&`` chains split), and each inline span
    `` `lesioncurv …` `` that names an output (``-o``) or is ``lesioncurv
    config``/``--help``/``--version``. A shorter inline span (``lesioncurv
    batch``, ``lesioncurv batch --jobs 2``) names a command or option in prose:
    it is checked to exist (its sub-command's ``--help`` lists every option it
    names) rather than run.

Which commands run
    ``lesioncurv …`` and ``python -m lesioncurv …`` commands run, in process
    (``lesioncurv.cli.main``, the function behind the console script), in a
    sandbox folder. Not run, by rule: ``pip``, ``python -m pytest``, ``python
    benchmarks/…``, ``python examples/…`` and ``python -c …`` (installs, the
    test suite, and benchmarks or studies that take minutes to hours), cluster
    commands (``--scheduler``, ``srun``, ``sbatch``, ``dask``), ``lesioncurv
    lidc …`` (needs the LIDC-IDRI download; tests/test_lidc.py covers it),
    commands on the studies' outputs (paths under ``out/``) and ``python -m
    lesioncurv.document`` (it writes the docs; tests/test_rows.py checks them).
    A block runs in order in one sandbox, as a reader would type it; a
    command that uses the output (``-o``) of a skipped one is skipped too.

Placeholders
    The sandbox holds ``phantoms/`` and ``tests/`` (links to the repository's)
    and small bundled masks under the names the pages use: ``case1.nii.gz``
    and ``lesion.nii.gz`` (the IBSI phantom mask), ``case2.nrrd`` (PyRadiomics'
    breast1 label), ``case3.nii.gz`` (the bundled two-lesion phantom),
    ``cases.csv`` (case1 and case2, PyRadiomics' format). Sizes are
    capped so the test stays short: ``--n-per-class`` to 2, ``--jobs`` to 2.

Expected exit status
    0, unless the line ends in a comment ``# exits N`` (or ``# exit status N``).
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from lesioncurv.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL_LANGUAGES = {"bash", "sh", "shell", "console"}
#: Leading words of commands that are never run (see the module's docstring).
NOT_RUN = (
    "pip ",
    "python -m pytest",
    "python benchmarks/",
    "python examples/",
    "python -c",
    "srun ",
    "sbatch ",
    "dask ",
    "python -m lesioncurv.document",
    "lesioncurv lidc",
)
CAPS = {"--n-per-class": 2, "--jobs": 2}
SELF_SUFFICIENT = ("lesioncurv config", "lesioncurv --help", "lesioncurv --version")


@dataclass(frozen=True)
class Command:
    """One command found on a page."""

    page: str
    line: int
    text: str
    expected: int


def _expected_status(comment: str) -> int:
    found = re.search(r"exit(?:s| status)\s+(\d+)", comment)
    return int(found.group(1)) if found else 0


def _split_comment(line: str) -> tuple[str, str]:
    """Return ``(command, comment)``: a ``#`` after white space starts a comment."""
    found = re.search(r"\s#", line)
    return (line[: found.start()], line[found.end() :]) if found else (line, "")


def _blocks(page: Path) -> list[list[Command]]:
    """Return the commands of each shell block of a page, in order."""
    text = page.read_text(encoding="utf-8")
    blocks = []
    for match in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M):
        if match.group(1) not in SHELL_LANGUAGES:
            continue
        first_line = text[: match.start(2)].count("\n") + 1
        commands = []
        body = match.group(2).replace("\\\n", " ")
        for offset, raw in enumerate(body.splitlines()):
            command, comment = _split_comment(raw.strip())
            if not command.strip():
                continue
            expected = _expected_status(comment)
            for part in command.split("&&"):
                if part.strip():
                    name = page.relative_to(ROOT).as_posix()
                    commands.append(Command(name, first_line + offset, part.strip(), expected))
        blocks.append(commands)
    return blocks


def _inline(page: Path) -> list[Command]:
    """Return the inline `` `lesioncurv …` `` spans of a page (outside fenced blocks)."""
    # Blank out fenced blocks but keep their line breaks, so line numbers stay right.
    text = re.sub(
        r"^```.*?^```",
        lambda block: "\n" * block.group(0).count("\n"),
        page.read_text(encoding="utf-8"),
        flags=re.S | re.M,
    )
    found = []
    for match in re.finditer(r"`((?:lesioncurv|python -m lesioncurv) [^`]+)`", text):
        span = " ".join(match.group(1).split())
        line = text[: match.start()].count("\n") + 1
        found.append(Command(page.relative_to(ROOT).as_posix(), line, span, 0))
    return found


def _is_runnable_inline(command: Command) -> bool:
    text = command.text
    if "[" in text or "<" in text or "…" in text or "..." in text:
        return False  # a synopsis, not a command line
    return bool(re.search(r"(^|\s)-o\s", text)) or text in SELF_SUFFICIENT


def _skipped(command: Command) -> bool:
    text = command.text
    return (
        text.startswith(NOT_RUN)
        or "--scheduler" in text
        or bool(re.search(r"(^|[\s=])out/", text))
        or not text.startswith(("lesioncurv", "python -m lesioncurv"))
    )


def _inputs_and_outputs(command: Command) -> tuple[list[str], set[str]]:
    """Return a command's words but its outputs, and the paths it writes (``-o X``, ``> X``)."""
    text, _, redirected = command.text.partition(">")
    words = shlex.split(text)
    outputs = {words[i + 1].rstrip("/") for i, w in enumerate(words[:-1]) if w == "-o"}
    if redirected.strip():
        outputs.add(redirected.strip())
    inputs = [w for i, w in enumerate(words) if not (i and words[i - 1] == "-o")]
    return inputs, outputs


def _capped(argv: list[str]) -> list[str]:
    out = list(argv)
    for position, word in enumerate(out[:-1]):
        if word in CAPS and out[position + 1].isdigit():
            out[position + 1] = str(min(int(out[position + 1]), CAPS[word]))
    return out


def _run(command: Command, folder: Path, monkeypatch: pytest.MonkeyPatch) -> int:
    """Return the exit status of one command run in ``folder`` (``>`` redirects stdout)."""
    text, _, target = command.text.partition(">")
    words = shlex.split(text)
    words = words[3:] if words[:3] == ["python", "-m", "lesioncurv"] else words[1:]
    monkeypatch.chdir(folder)
    stdout = io.StringIO()
    try:
        with contextlib.redirect_stdout(stdout):
            status = main(_capped(words))
    except SystemExit as exit_:  # argparse: --help, --version, usage errors
        status = exit_.code if isinstance(exit_.code, int) else 1
    if target.strip():
        (folder / target.strip()).write_text(stdout.getvalue(), encoding="utf-8")
    return status


def _sandbox(folder: Path) -> Path:
    import SimpleITK as sitk

    folder.mkdir(parents=True, exist_ok=True)
    for name in ("phantoms", "tests"):
        (folder / name).symlink_to(ROOT / name, target_is_directory=True)
    ibsi = ROOT / "tests" / "data" / "ibsi" / "mask.nii.gz"
    shutil.copy(ibsi, folder / "case1.nii.gz")
    shutil.copy(ibsi, folder / "lesion.nii.gz")
    shutil.copy(ROOT / "phantoms" / "data" / "two_lesions.nii.gz", folder / "case3.nii.gz")
    breast = sitk.ReadImage(str(ROOT / "tests" / "data" / "pyradiomics" / "breast1_label.nrrd"))
    sitk.WriteImage(breast, str(folder / "case2.nrrd"))
    (folder / "cases.csv").write_text("Image,Mask\n,case1.nii.gz\n,case2.nrrd\n")
    return folder


def _block_cases() -> list[tuple[str, list[Command]]]:
    cases = []
    for page in PAGES:
        for commands in _blocks(page):
            runnable: list[Command] = []
            made: set[str] = set()  # outputs of the commands run so far
            unmade: set[str] = set()  # outputs of skipped commands only
            for command in commands:
                inputs, outputs = _inputs_and_outputs(command)
                uses_unmade = (
                    any(word.startswith(tuple(unmade)) for word in inputs) if unmade else False
                )
                if _skipped(command) or uses_unmade:
                    unmade |= outputs - made
                    continue
                made |= outputs
                unmade -= outputs
                runnable.append(command)
            if runnable:
                cases.append((f"{runnable[0].page}:{runnable[0].line}", runnable))
    return cases


def _inline_cases() -> tuple[list[Command], list[Command]]:
    run, mentioned = [], []
    for page in PAGES:
        for command in _inline(page):
            if _skipped(command):
                continue
            (run if _is_runnable_inline(command) else mentioned).append(command)
    return run, mentioned


BLOCKS = _block_cases()
INLINE_RUN, INLINE_MENTIONED = _inline_cases()


def test_the_pages_have_commands_to_check():
    # A broken extractor would pass every test below by finding nothing.
    assert len(BLOCKS) >= 4 and len(INLINE_RUN) >= 2 and len(INLINE_MENTIONED) >= 5
    pages = {commands[0].page for _, commands in BLOCKS}
    assert {"README.md", "docs/batch.md", "docs/validation.md"} <= pages


@pytest.mark.parametrize(("where", "commands"), BLOCKS, ids=[where for where, _ in BLOCKS])
def test_shell_block_runs_as_documented(where, commands, tmp_path, monkeypatch):
    folder = _sandbox(tmp_path / "sandbox")
    for command in commands:
        status = _run(command, folder, monkeypatch)
        assert status == command.expected, (
            f"{command.page}, line {command.line}: `{command.text}` exited {status}, "
            f"the page says {command.expected}"
        )


@pytest.mark.parametrize(
    "command", INLINE_RUN, ids=[f"{c.page}:{c.line}:{c.text}" for c in INLINE_RUN]
)
def test_inline_command_runs_as_documented(command, tmp_path, monkeypatch):
    folder = _sandbox(tmp_path / "sandbox")
    status = _run(command, folder, monkeypatch)
    assert status == command.expected, (
        f"{command.page}, line {command.line}: `{command.text}` exited {status}"
    )


def test_commands_and_options_named_in_prose_exist(capsys):
    helps: dict[str, str] = {}
    for command in INLINE_MENTIONED:
        words = command.text.split()
        sub = words[1]
        if sub not in helps:
            with pytest.raises(SystemExit) as exit_:
                main([sub, "--help"])
            assert exit_.value.code == 0, f"{command.page}: no command `lesioncurv {sub}`"
            helps[sub] = capsys.readouterr().out
        for option in (word for word in words[2:] if word.startswith("--")):
            assert option.split("=")[0] in helps[sub], (
                f"{command.page}, line {command.line}: `lesioncurv {sub}` has no {option}"
            )
