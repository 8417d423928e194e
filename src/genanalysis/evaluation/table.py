"""Plain-text tables of metrics (one row per category, method or shape)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from numbers import Integral, Real

from genanalysis.errors import InputError


def _cell(value, fmt: str) -> tuple[str, bool]:
    """Text of one cell and whether it is numeric (right-aligned)."""
    if value is None:
        return "-", True
    if isinstance(value, bool):
        return str(value), False
    if isinstance(value, Integral):
        return str(int(value)), True
    if isinstance(value, Real):
        return format(float(value), fmt), True
    return str(value), False


def format_table(rows: Sequence[Mapping[str, object]], columns: Sequence[str] | None = None,
                 floatfmt: str | Mapping[str, str] = ".3f") -> str:
    """Format metric rows as an aligned text table.

    Parameters
    ----------
    rows : list of dict column -> value
        Values may be str, int, float (NaN prints as ``nan``) or None (``-``); a
        column missing from a row also prints ``-``.
    columns : list of str, optional
        Column order (default: every key, in order of first appearance).
    floatfmt : str or dict column -> str
        Format spec of float cells (e.g. ``".1f"``), per column if a dict (columns
        not in it use ``".3f"``).

    Returns
    -------
    str
        Header line, a rule of dashes, one line per row; no trailing newline. Numbers
        are right-aligned, text left-aligned.
    """
    if len(rows) == 0:
        raise InputError("format_table needs at least one row")
    if columns is None:
        columns = list(dict.fromkeys(key for row in rows for key in row))
    columns = [str(c) for c in columns]
    if not columns:
        raise InputError("format_table: the rows have no columns")

    def spec(col: str) -> str:
        return floatfmt.get(col, ".3f") if isinstance(floatfmt, Mapping) else floatfmt

    try:
        cells = [[_cell(row.get(col), spec(col)) for col in columns] for row in rows]
    except (ValueError, TypeError) as err:
        raise InputError(f"format_table: bad float format ({err})") from None
    widths = [max(len(col), *(len(r[i][0]) for r in cells)) for i, col in enumerate(columns)]
    numeric = [all(r[i][1] for r in cells) for i in range(len(columns))]

    def line(texts: Sequence[str]) -> str:
        parts = [t.rjust(w) if num else t.ljust(w) for t, w, num in zip(texts, widths, numeric)]
        return "  ".join(parts).rstrip()

    out = [line(columns), "  ".join("-" * w for w in widths)]
    out += [line([c[0] for c in r]) for r in cells]
    return "\n".join(out)
