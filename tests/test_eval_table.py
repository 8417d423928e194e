"""format_table: alignment, formats, missing cells."""

from __future__ import annotations

import pytest

from genanalysis.errors import InputError
from genanalysis.evaluation.table import format_table


def test_layout_by_hand():
    rows = [
        {"category": "chair", "miou": 88.44, "shapes": 704},
        {"category": "airplane", "miou": 79.1, "pck": float("nan")},
    ]
    text = format_table(rows, floatfmt=".1f")
    assert text.splitlines() == [
        "category  miou  shapes  pck",
        "--------  ----  ------  ---",
        "chair     88.4     704    -",
        "airplane  79.1       -  nan",
    ]


def test_column_order_and_per_column_formats():
    rows = [{"a": 1.23456, "b": 0.5, "name": "x"}]
    text = format_table(rows, columns=["name", "b", "a"], floatfmt={"a": ".2f"})
    assert text.splitlines()[0].split() == ["name", "b", "a"]
    assert text.splitlines()[2].split() == ["x", "0.500", "1.23"]


def test_mixed_column_is_left_aligned_and_errors():
    text = format_table([{"v": "long text"}, {"v": 1.0}])
    assert text.splitlines()[3] == "1.000"
    with pytest.raises(InputError, match="at least one row"):
        format_table([])
    with pytest.raises(InputError, match="bad float format"):
        format_table([{"v": 1.0}], floatfmt="%q")
