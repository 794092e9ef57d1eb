"""Where the compiled (numba) kernels are cached, and the notice printed while they compile.

numba compiles each kernel the first time it runs and keeps the machine code
in a cache (``cache=True``), by default in ``__pycache__`` beside the
installed source, so a machine compiles once. A read-only install (a
container image, a shared cluster environment) cannot keep it there; then
:func:`configure_cache` points ``NUMBA_CACHE_DIR`` at a per-user folder (a
one-line notice on stderr when it first makes it), unless the user set
``NUMBA_CACHE_DIR`` already. It runs on ``import lesioncurv``, before any
kernel module imports numba, and costs a few system calls. Processes started
from this one (batch workers) inherit the variable.

This is a bottom-layer module: it imports neither numba nor any stage.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "COMPILE_NOTICE",
    "CompileNotice",
    "announce_compiling",
    "cache_directory",
    "configure_cache",
    "user_cache_directory",
]

#: The one line said while the kernels compile (numbers measured on the
#: 2-core development machine, default configuration; see docs/architecture.md).
COMPILE_NOTICE = (
    "lesioncurv: compiling the curvature kernels once for this machine (about 10 s); "
    "later runs load them from the cache"
)

_PACKAGE = Path(__file__).resolve().parent


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder``, or in its nearest existing parent.

    Tried, as numba does, rather than asked (``os.access``): permission bits
    do not tell about read-only mounts, ACLs or a root without privileges.
    """
    while not folder.exists():
        if folder.parent == folder:
            return False
        folder = folder.parent
    probe = folder / f".lesioncurv-write-test-{os.getpid()}"
    try:
        os.close(os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
    except OSError:
        return False
    try:
        os.unlink(probe)
    except OSError:
        pass
    return True


def user_cache_directory(environ: Mapping[str, str] | None = None) -> Path:
    """Return the per-user folder for lesioncurv's compiled kernels on this platform.

    ``%LOCALAPPDATA%\\lesioncurv\\numba`` on Windows,
    ``~/Library/Caches/lesioncurv/numba`` on macOS and
    ``$XDG_CACHE_HOME/lesioncurv/numba`` (default ``~/.cache``) elsewhere.
    """
    environ = os.environ if environ is None else environ
    if sys.platform == "win32" and environ.get("LOCALAPPDATA"):
        base = Path(environ["LOCALAPPDATA"])
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "lesioncurv" / "numba"


def cache_directory(
    package: Path = _PACKAGE,
    environ: Mapping[str, str] | None = None,
    *,
    writable: Callable[[Path], bool] = _writable,
) -> Path | None:
    """Return the folder the kernels should be cached in, or None for numba's default.

    None when ``NUMBA_CACHE_DIR`` is set or the install folder ``package`` is
    writable (numba then caches in its ``__pycache__`` folders); otherwise the
    :func:`user_cache_directory`, or a per-user temporary folder when even that
    cannot be written.
    """
    environ = os.environ if environ is None else environ
    if environ.get("NUMBA_CACHE_DIR") or writable(package / "__pycache__"):
        return None
    try:
        user = user_cache_directory(environ)
    except RuntimeError:  # no home directory
        user = None
    if user is not None and writable(user):
        return user
    import tempfile

    who = os.getuid() if hasattr(os, "getuid") else os.getpid()
    return Path(tempfile.gettempdir()) / f"lesioncurv-numba-{who}"


def configure_cache() -> Path | None:
    """Point ``NUMBA_CACHE_DIR`` at :func:`cache_directory` when the install is read-only.

    Returns the folder chosen, or None when numba's default (or the user's
    ``NUMBA_CACHE_DIR``) stands. Says so in one line on stderr when it creates
    the folder, i.e. the first time on this machine.
    """
    try:
        folder = cache_directory()
    except OSError:
        return None
    if folder is None:
        return None
    if not folder.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            return None
        print(
            f"lesioncurv: {_PACKAGE} is read-only; compiled kernels are cached in {folder} "
            "(set NUMBA_CACHE_DIR to choose another folder)",
            file=sys.stderr,
        )
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    numba_config = sys.modules.get("numba.core.config")
    if numba_config is not None:  # numba was imported first: it read the variable already
        numba_config.CACHE_DIR = str(folder)  # type: ignore[attr-defined]
    return folder


class CompileNotice:
    """Calls ``say`` once, when numba first compiles (not loads) one of lesioncurv's kernels.

    Use as a context manager around work that may compile; ``say`` runs in
    the compiling thread. Loading a cached kernel is silent.
    """

    def __init__(self, say: Callable[[], None]) -> None:
        self._say = say
        self._said = False
        self._lock = threading.Lock()
        self._listener: Any = None

    @property
    def said(self) -> bool:
        """Whether a compilation was announced."""
        return self._said

    def _on_compile(self, dispatcher: Any) -> None:
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        if not module.startswith("lesioncurv"):
            return
        with self._lock:
            if self._said:
                return
            self._said = True
        self._say()

    def __enter__(self) -> CompileNotice:
        from numba.core import event

        notice = self

        class _Listener(event.Listener):
            def on_start(self, data: event.Event) -> None:
                notice._on_compile(data.data.get("dispatcher"))

            def on_end(self, data: event.Event) -> None:
                pass

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc: object) -> None:
        from numba.core import event

        event.unregister("numba:compile", self._listener)


#: Held (never released) once this process has said :data:`COMPILE_NOTICE`.
_announced = threading.Lock()


def announce_compiling() -> None:
    """Say :data:`COMPILE_NOTICE` on stderr, once per process, above any progress bar."""
    if not _announced.acquire(blocking=False):
        return
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        print(COMPILE_NOTICE, file=sys.stderr, flush=True)
    else:
        tqdm.write(COMPILE_NOTICE, file=sys.stderr)
