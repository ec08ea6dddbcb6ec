"""SUMO's own error text, condensed to the one line the user sees.

Why: libsumo raises ``TraCIException("Process Error")`` when SUMO refuses to start and
prints the real reason, over several lines, to file descriptor 2 ("Error: unexpected end
of input / In file '...net.xml' / At line/column 11/73."). The reason and the file it
names are what the user needs; :func:`condense` extracts them and :class:`SumoError`
carries them as an :class:`~sumo_pf.errors.InputError` (exit 2, one line).
"""
from __future__ import annotations

import re

from sumo_pf.errors import InputError

#: SUMO names the file it could not read like this
_FILE = re.compile(r"\b(?:In file|File) '([^']+)'")
#: the line SUMO adds after any error; says nothing
_NOISE = ("Quitting (on error).",)
#: longest SUMO text passed on (a corrupt file can make SUMO quote kilobytes)
MAX_CHARS = 400


class SumoError(InputError):
    """SUMO refused an input or a command; ``sumo_message`` is its own text (one line)."""

    def __init__(self, message: str, *, file: str | None = None, sumo_message: str = "",
                 time: float | None = None) -> None:
        super().__init__(message, file=file)
        self.sumo_message = sumo_message
        self.time = time


def is_libsumo_error(exc: BaseException) -> bool:
    """A libsumo TraCIException / FatalTraCIError (tested by module: importing libsumo
    only to compare would start nothing but still write SUMO_HOME)."""
    return type(exc).__module__.startswith("libsumo") and type(exc).__name__ in (
        "TraCIException", "FatalTraCIError")


def condense(text: str) -> tuple[str, str | None]:
    """SUMO's "Error: ..." blocks in ``text`` as one line, and the first file they name.

    Continuation lines (indented) belong to the error above them; a file SUMO names goes
    into the returned file, not the line. Returns ("", None) when there is no error."""
    blocks: list[list[str]] = []
    current: list[str] | None = None
    for line in text.splitlines():
        if line.startswith("Error:"):
            current = [line[len("Error:"):].strip()]
            blocks.append(current)
        elif current is not None and line[:1].isspace() and line.strip():
            current.append(line.strip())
        else:
            current = None
    file = None
    parts = []
    for block in blocks:
        words = []
        for piece in block:
            m = _FILE.search(piece)
            if m and file is None:
                file = m.group(1)
            if piece.startswith("In file '") and m:
                continue  # the file goes into the prefix
            if piece not in _NOISE:
                words.append(piece)
        if words:
            parts.append("; ".join(words))
    line = "; ".join(dict.fromkeys(parts))  # SUMO repeats some errors; keep each once
    if len(line) > MAX_CHARS:
        line = line[:MAX_CHARS - 3] + "..."
    return line, file


def start_error(captured: str, exc: BaseException) -> SumoError:
    """The error for a failed ``libsumo.start``: SUMO's reason and file, or its exception."""
    said, file = condense(captured)
    said = said or str(exc) or type(exc).__name__
    return SumoError(f"SUMO could not start: {said}", file=file, sumo_message=said)


def run_error(exc: BaseException, log_text: str, time: float | None) -> SumoError:
    """The error for a libsumo exception during a simulation: SUMO's text and its time."""
    said = " ".join(str(exc).split()) or type(exc).__name__
    logged, file = condense(log_text)
    if logged and logged not in said:
        said = f"{said} ({logged})"
    when = f" at t={time:g} s (SUMO time)" if time is not None else ""
    return SumoError(f"SUMO refused a command{when}: {said}", file=file, sumo_message=said,
                     time=time)
