"""Validated CSV reading shared by every reader of a delimited text file.

Why one module: a bad cell must always be reported the same way, as one
:class:`~sumo_pf.errors.InputError` naming file, physical line and column, whatever the format.
Two entry points, because the files come in two sizes:

* :func:`read_chunked` streams a large file (raw NGSIM is ~150 MB) through pandas' C parser
  with typed columns, a per-chunk filter (so a ``time_range`` never holds the whole file in
  memory) and the 1-based physical line of every row in ``_row``;
* :func:`read_numeric_csv` reads a small file whole as text and converts the required
  columns, so empty cells can be allowed (OpenACC) and the header found after metadata lines.
"""
from __future__ import annotations

import re
from contextlib import closing
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import pandas as pd

from sumo_pf.errors import InputError

#: bytes of a file's start that format detection and header parsing look at
HEAD_BYTES = 65536


def head_text(path: Path, n: int = HEAD_BYTES) -> str:
    """The first ``n`` bytes decoded leniently (a BOM dropped, bad bytes replaced)."""
    with open(path, "rb") as fh:
        raw = fh.read(n)
    return raw.decode("utf-8-sig", errors="replace")


def first_lines(head: str, n: int = 5) -> list[str]:
    """The first ``n`` non-blank lines of ``head``."""
    return [ln for ln in head.splitlines() if ln.strip()][:n]


def first_data_line(path: Path) -> int:
    """1-based number of the first non-blank line (where a header-less file starts)."""
    with open(path, "rb") as fh:
        for k, raw in enumerate(fh, start=1):
            if raw.strip():
                return k
    return 1


def line_text(path: Path, row: int) -> str:
    """Physical line ``row`` (1-based), for error messages only."""
    with open(path, "rb") as fh:
        for k, raw in enumerate(fh, start=1):
            if k == row:
                return raw.decode("utf-8", errors="replace").rstrip("\r\n")
    return ""


def refuse_nul(path: Path, block: int = 1 << 20) -> None:
    """A NUL byte is never text: refuse it naming its line and field (pandas' C parser
    reads it as the end of a cell and would silently accept the damaged line)."""
    line, tail = 1, b""
    with open(path, "rb") as fh:
        while True:
            data = fh.read(block)
            if not data:
                return
            k = data.find(b"\x00")
            if k < 0:
                line += data.count(b"\n")
                tail = data[data.rfind(b"\n") + 1:] if b"\n" in data else tail + data
                continue
            before = data[:k]
            line += before.count(b"\n")
            start = tail + before if b"\n" not in before else before[before.rfind(b"\n") + 1:]
            raise InputError("holds a NUL byte (binary damage, not text)", file=path, row=line,
                             column=f"field {start.count(b',') + 1}")


def field_count(line: str, sep: str) -> int:
    """Fields on ``line``: split on commas, or on runs of whitespace for ``sep=" "``."""
    if not line.strip():
        return 0
    return len(line.split(",")) if sep == "," else len(line.split())


def csv_header(path: Path, expected: Iterable[str]) -> tuple[list[str], dict[str, str]]:
    """The file's header and a map canonical name -> the file's spelling (case varies)."""
    lines = head_text(path).splitlines()
    if not lines or not lines[0].strip():
        raise InputError("first line is empty; expected a header", file=path, row=1)
    cols = [c.strip().strip('"') for c in lines[0].split(",")]
    by_lower = {c.lower(): c for c in cols}
    spelling = {}
    for name in expected:
        if name.lower() not in by_lower:
            raise InputError(f"header lacks column {name!r}", file=path, row=1)
        spelling[name] = by_lower[name.lower()]
    return cols, spelling


# --------------------------------------------------------------------------- large files
def _parse_error_row(message: str) -> int | None:
    m = re.search(r"line (\d+)", message)
    return int(m.group(1)) if m else None


def _find_bad_number(path: Path, kw: dict[str, Any], skip: int, nrows: int,
                     numeric: list[str], first_line: int,
                     colname: Callable[[Any], str]) -> InputError:
    """Re-read one chunk as text to locate the cell the float parser rejected."""
    kw = {**kw, "dtype": str, "skiprows": skip, "nrows": nrows}
    kw.pop("chunksize", None)
    if kw.get("header") == 0:  # keep the header so the names stay
        kw["skiprows"] = range(1, 1 + skip)
    text = pd.read_csv(path, **kw)
    for j, c in enumerate(text.columns):
        if c not in numeric:
            continue
        col = text[c]
        bad = col.notna() & pd.to_numeric(col, errors="coerce").isna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            return InputError(f"value {col.iloc[i]!r} is not a number", file=path,
                              row=first_line + i, column=colname(c))
    return InputError("a value is not a number", file=path)


def _check_missing(path: Path, chunk: pd.DataFrame, cols: list[Any], sep: str,
                   n_fields: int, colname: Callable[[Any], str]) -> None:
    """An empty or NaN cell: say whether the line is short (truncated) or the value bad."""
    miss = chunk[cols].isna().to_numpy()
    if not miss.any():
        return
    i, j = np.argwhere(miss)[0]
    row = int(chunk["_row"].iloc[i])
    line = line_text(path, row)
    got = field_count(line, sep)
    if got != n_fields:
        raise InputError(f"line has {got} fields, expected {n_fields} (truncated row?)",
                         file=path, row=row)
    raise InputError("value is missing or NaN", file=path, row=row, column=colname(cols[j]))


def _chunks(path: Path, kw: dict[str, Any], *, first_data: int, numeric: list[Any],
            colname: Callable[[Any], str]) -> Iterable[pd.DataFrame]:
    """The chunks of ``path`` with ``_row`` set; a cell the float parser rejects is
    located by re-reading that chunk as text."""
    consumed = 0
    with pd.read_csv(path, **kw) as reader:
        while True:
            try:
                chunk = next(reader)
            except StopIteration:
                return
            except ValueError as exc:
                if isinstance(exc, pd.errors.ParserError):
                    raise
                raise _find_bad_number(path, kw, consumed, kw["chunksize"], numeric,
                                       first_data + consumed, colname) from None
            rows = first_data + consumed + np.arange(len(chunk))
            consumed += len(chunk)
            yield chunk.assign(_row=rows)


def read_chunked(path: Path, *, sep: str, header: bool, n_fields: int,
                 numeric: list[Any], text_cols: list[Any],
                 colname: Callable[[Any], str], keep: Callable[[pd.DataFrame], pd.DataFrame],
                 chunksize: int, checked: list[Any] | None = None) -> pd.DataFrame:
    """Read ``path`` with pandas' C parser in chunks, keeping what ``keep`` returns.

    Every data row gets its physical 1-based line in ``_row``; blank lines are counted and
    skipped; every parser failure becomes an :class:`InputError` naming file, row, column.
    ``checked`` are the columns that must not be empty (default: all of them).
    """
    refuse_nul(path)
    dtype = {c: "float64" for c in numeric}
    dtype.update({c: str for c in text_cols})
    # no usecols ever: with any usecols, pandas silently ignores extra fields on a line
    kw: dict[str, Any] = dict(header=0 if header else None, dtype=dtype,
                              skip_blank_lines=False, chunksize=chunksize, engine="c",
                              na_filter=True, encoding="utf-8-sig", encoding_errors="replace")
    kw["sep"] = sep if sep == "," else r"\s+"
    must = checked if checked is not None else numeric + text_cols
    kept: list[pd.DataFrame] = []
    try:
        with closing(_chunks(path, kw, first_data=2 if header else 1, numeric=numeric,
                             colname=colname)) as chunks:
            for chunk in chunks:
                blank = chunk[[c for c in chunk.columns if c != "_row"]].isna().all(axis=1)
                if blank.any():  # count a row as blank only if its line really is empty
                    chunk = chunk[~blank.to_numpy()]
                _check_missing(path, chunk, must, sep, n_fields, colname)
                chunk = keep(chunk)
                if len(chunk):
                    kept.append(chunk)
    except pd.errors.ParserError as exc:
        row = _parse_error_row(str(exc))
        found = re.search(r"saw (\d+)", str(exc))
        why = (f"has {found.group(1)} fields, expected {n_fields}" if found
               else f"cannot be parsed ({exc})")
        raise InputError(f"line {why}", file=path, row=row) from None
    except pd.errors.EmptyDataError:
        raise InputError("file holds no data", file=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text file ({exc.reason})", file=path) from None
    if not kept:
        return pd.DataFrame()
    return pd.concat(kept, ignore_index=True)


_INT_TEXT = re.compile(r"([+-]?\d+)(?:\.0*)?")


def int64_column(path: Path, text: pd.Series, rows: np.ndarray, column: str) -> np.ndarray:
    """Integer ids from their TEXT, never through float64 (which merges ids above 2^53):
    ``"12"`` or ``"12.0"`` -> 12; anything else, or a value outside int64, is an InputError
    naming the file's line and column. Parsed once per distinct value (ids repeat)."""
    codes, uniq = pd.factorize(text.astype(str).str.strip(), sort=False)
    values = np.empty(len(uniq), dtype=np.int64)
    for k, u in enumerate(uniq):
        m = _INT_TEXT.fullmatch(u)
        n = int(m.group(1)) if m else None
        if n is None or not -2 ** 63 <= n < 2 ** 63:
            why = (f"id {u} does not fit in 64 bits (|id| >= 2^63)" if n is not None
                   else f"value {u!r} is not an integer")
            raise InputError(why, file=path, row=int(rows[int(np.argmax(codes == k))]),
                             column=column)
        values[k] = n
    if (codes < 0).any():
        raise InputError("value is missing", file=path, row=int(rows[int(np.argmax(codes < 0))]),
                         column=column)
    return values[codes]


def require_integers(path: Path, df: pd.DataFrame, cols: Iterable[Any],
                     colname: Callable[[Any], str]) -> None:
    """Columns read as floats that must hold whole numbers (ids, frames, lane labels)."""
    for c in cols:
        x = df[c].to_numpy()
        bad = x != np.round(x)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"value {x[i]!r} is not an integer", file=path,
                             row=int(df["_row"].iloc[i]), column=colname(c))


# --------------------------------------------------------------------------- small files
def read_numeric_csv(path: Path, required: Sequence[str], skiprows: int = 0,
                     allow_missing: bool = False, encoding: str = "utf-8-sig",
                     integers: Sequence[str] = ()) -> tuple[pd.DataFrame, np.ndarray]:
    """Read a CSV whose ``required`` columns must all be finite numbers; return the frame
    (floats; the ``integers`` columns int64, parsed from their text) and the 1-based
    physical line of each row. Bad cells raise :class:`InputError` naming file, line and
    column; ``allow_missing`` lets EMPTY cells through as NaN (never a short row, ``inf``
    or ``nan``: those are damage, not a missing sample)."""
    refuse_nul(path)
    try:
        raw = pd.read_csv(path, skiprows=skiprows, dtype=str, keep_default_na=False,
                          skip_blank_lines=False, encoding=encoding)
    except pd.errors.ParserError as exc:
        m = re.search(r"line (\d+)", str(exc))
        line = int(m.group(1)) + skiprows if m else None
        raise InputError(f"malformed CSV row ({exc})".split(", saw")[0], file=path,
                         row=line) from None
    except (UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"cannot read as CSV: {exc}", file=path) from None
    raw.columns = [str(c).strip() for c in raw.columns]
    missing = [c for c in required if c not in raw.columns]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}; found {', '.join(raw.columns)}",
                         file=path, row=skiprows + 1)
    lines = np.arange(len(raw)) + skiprows + 2
    _refuse_cut_tail(path, raw, lines)
    blank = (raw == "").all(axis=1).to_numpy()
    if blank.any():
        raise InputError("empty line", file=path, row=int(lines[np.flatnonzero(blank)[0]]))
    if allow_missing:  # empty cells pass: a line with too few fields must not (truncated)
        _refuse_short_lines(path, lines, raw.shape[1], encoding)
    out = pd.DataFrame(index=raw.index)
    for col in required:
        if col in integers:
            out[col] = int64_column(path, raw[col], lines, col)
            continue
        text = raw[col].str.strip()
        num = pd.to_numeric(text, errors="coerce")
        bad = num.isna() & ((text != "") | (not allow_missing))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            what = ("empty (missing value or truncated row)" if text.iloc[i] == ""
                    else f"{text.iloc[i]!r} is not a number")
            raise InputError(what, file=path, row=int(lines[i]), column=col)
        odd = ~np.isfinite(num.to_numpy(dtype=float)) & (text != "").to_numpy()
        if odd.any():
            i = int(np.flatnonzero(odd)[0])
            raise InputError(f"{text.iloc[i]!r} is not a finite number", file=path,
                             row=int(lines[i]), column=col)
        out[col] = num.astype(float)
    return out, lines


def _refuse_cut_tail(path: Path, raw: pd.DataFrame, lines: np.ndarray) -> None:
    """A file cut inside its last value: no final newline, and the last line's last cell is
    shorter than 90 % of the other (non-empty) cells of its column (numbers written by a
    program keep their width; a missing final newline alone is harmless and passes)."""
    if len(raw) < 3 or raw.shape[1] == 0:
        return
    with open(path, "rb") as fh:
        fh.seek(-1, 2)
        if fh.read(1) in (b"\n", b"\r"):
            return
    col = raw.iloc[:, -1].astype(str).str.strip()
    last, others = col.iloc[-1], col.iloc[:-1]
    others = others[others != ""]
    if last != "" and len(others) and len(last) < float(others.str.len().quantile(0.1)):
        raise InputError(f"the file ends without a newline inside {last!r}, shorter than the "
                         "other values of its column: a truncated last row", file=path,
                         row=int(lines[-1]), column=str(raw.columns[-1]))


def _refuse_short_lines(path: Path, lines: np.ndarray, n_fields: int, encoding: str) -> None:
    """pandas pads a short line with empty cells; count the fields of the line itself."""
    with open(path, encoding=encoding, newline="") as fh:
        text = fh.read().splitlines()
    for row in lines:
        got = text[int(row) - 1].count(",") + 1
        if got < n_fields:
            raise InputError(f"line has {got} fields, expected {n_fields} (truncated row?)",
                             file=path, row=int(row))


def read_text_columns(path: Path) -> pd.DataFrame:
    """A small CSV as text with stripped column names, for the few non-numeric columns
    (highD's class, lane markings) read beside :func:`read_numeric_csv`."""
    raw = pd.read_csv(path, dtype=str, keep_default_na=False)
    raw.columns = [c.strip() for c in raw.columns]
    return raw
