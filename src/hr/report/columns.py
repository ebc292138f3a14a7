"""One type per column in every table the report writes (issue 39): :func:`typed`."""

from __future__ import annotations

import numpy as np
import pandas as pd

# columns of text as the paper prints it ("1.00", "p < 0.001"; Table 1's "64" beside "ReLU"): text by definition
AS_PRINTED = ("paper", "Specification")
TEXT_SUFFIX = "_text"


def typed(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with one type per column, as written to CSV: a column that mixes numbers (or booleans) with text
    (a reason such as "not reached", a setting's value, a span) keeps the numbers, empty where the text was,
    and the text moves to a column of its own beside it, ``<column>_text`` (empty where the number is).
    Columns of :data:`AS_PRINTED` stay text."""
    out = df.copy()
    for col in list(df.columns):
        if col in AS_PRINTED or not (pd.api.types.is_object_dtype(df[col]) or pd.api.types.is_string_dtype(df[col])):
            continue
        values = df[col]
        is_bool = values.map(lambda v: isinstance(v, (bool, np.bool_)))
        number = pd.to_numeric(values.where(~is_bool), errors="coerce")
        text = values.notna() & number.isna() & ~is_bool & values.astype(str).ne("")
        if not text.any() or not (number.notna() | is_bool).any():
            continue
        kept = values.where(is_bool) if is_bool.any() and number.isna().all() else number
        at = out.columns.get_loc(col)
        out[col] = kept
        out.insert(at + 1, col + TEXT_SUFFIX, values.where(text, "").astype(str))
    return out
