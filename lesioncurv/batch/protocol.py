"""The messages between a batch's parent process and a worker child, and their framing.

Over the child's stdin the parent sends :class:`Start` once, then one
:class:`RunCase` at a time; closing stdin asks the child to exit. Over the
child's stdout the child answers :class:`Ready` (or :class:`StartFailed`) to
``Start``, and :class:`CaseDone` or :class:`CaseFailed` to each ``RunCase``;
while it starts it may first say :class:`Compiling` (once).

Every message is a pickle preceded by its length (8 bytes, big-endian), so a
reader knows where one ends. The child reads blocking (:func:`read_message`);
the parent reads whatever bytes :func:`select.select` says are there and
takes whole messages out of a :class:`MessageBuffer`.
"""

from __future__ import annotations

import pickle
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import IO, Any, TypeAlias

from lesioncurv.batch.cases import Case
from lesioncurv.batch.errors import CaseFailure

__all__ = [
    "CaseDone",
    "CaseFailed",
    "CaseOutcome",
    "Compiling",
    "MessageBuffer",
    "Ready",
    "RunCase",
    "Start",
    "StartFailed",
    "encode_message",
    "read_message",
    "write_message",
]

_HEADER = struct.Struct(">Q")


# -- parent -> child ---------------------------------------------------------
@dataclass(frozen=True)
class Start:
    """What the child needs before its first case (sent once).

    Attributes
    ----------
    config : mapping or None
        Validated configuration passed to the case function.
    case_function : callable or None
        Module-level function (pickled by reference); ``None`` means
        :func:`lesioncurv.rows.extract`.
    address_space_limit : int or None
        Bytes of address space the child caps itself at (``RLIMIT_AS``), when
        the parent cannot watch its resident memory.
    """

    config: Mapping[str, Any] | None
    case_function: Callable[..., Any] | None
    address_space_limit: int | None


@dataclass(frozen=True)
class RunCase:
    """Run this case and answer with its outcome."""

    case: Case


# -- child -> parent ---------------------------------------------------------
@dataclass(frozen=True)
class Ready:
    """The child has loaded the case function and waits for cases."""


@dataclass(frozen=True)
class Compiling:
    """The child's warm-up has begun compiling kernels (an empty cache); ``Ready`` follows."""


@dataclass(frozen=True)
class StartFailed:
    """The child cannot run cases: ``reason`` is ``"<TypeName>: <message>"``."""

    reason: str


@dataclass(frozen=True)
class CaseDone:
    """A case produced rows.

    Attributes
    ----------
    case_id : str
    rows : list of dict
        The case function's rows.
    elapsed : float
        Seconds the case took, measured where it ran.
    """

    case_id: str
    rows: list[dict[str, Any]]
    elapsed: float


@dataclass(frozen=True)
class CaseFailed:
    """A case produced no rows; ``failure``'s type says why.

    Sent by the child when the case function raised; made by the parent when
    it killed the child (timeout, memory) or the child died.

    Attributes
    ----------
    case_id : str
    failure : CaseFailure
    elapsed : float
        Seconds the case took.
    """

    case_id: str
    failure: CaseFailure
    elapsed: float


#: What running one case gives, wherever it ran.
CaseOutcome: TypeAlias = CaseDone | CaseFailed


# -- framing -------------------------------------------------------------------
def encode_message(message: object) -> bytes:
    """Return one message pickled, with its length in front."""
    payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return _HEADER.pack(len(payload)) + payload


def write_message(stream: IO[bytes], message: object) -> None:
    """Send one message and flush it."""
    stream.write(encode_message(message))
    stream.flush()


def read_message(stream: IO[bytes]) -> object | None:
    """Return the next message of a blocking stream, or None at end of file."""
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        return None
    (size,) = _HEADER.unpack(header)
    payload = stream.read(size)
    if len(payload) < size:
        return None
    return pickle.loads(payload)


class MessageBuffer:
    """Bytes read from a stream so far, and the whole messages among them."""

    def __init__(self) -> None:
        self._data = bytearray()

    def feed(self, chunk: bytes) -> None:
        """Add bytes read from the stream."""
        self._data += chunk

    def take(self) -> object | None:
        """Return the first complete message (removing it), or None if none is complete."""
        if len(self._data) < _HEADER.size:
            return None
        (size,) = _HEADER.unpack_from(self._data)
        end = _HEADER.size + size
        if len(self._data) < end:
            return None
        payload = bytes(self._data[_HEADER.size : end])
        del self._data[:end]
        return pickle.loads(payload)
