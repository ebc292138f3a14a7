"""Values as given (a notebook parameter, or the text after ``-p name=``) turned into a field's type, or a
one-line :class:`~hr.report.profiles.schema.ProfileError`: lists from ``[1, 2]`` or ``1,2``, booleans from
``true``, finite floats only, integers within int64."""

from __future__ import annotations

import ast
import math
import typing
from typing import Any

from .schema import INT_MAX, ProfileError


def parse_assignment(text: str) -> tuple[str, str]:
    """Split ``name=value`` as given to ``-p``."""
    if "=" not in text:
        raise ProfileError(f"-p: expected name=value, got {text!r}")
    key, _, value = text.partition("=")
    return key.strip(), value.strip()


def coerce(key: str, raw: Any, hint: Any) -> Any:
    """Turn ``raw`` (a value, or the string given on a command line) into the field's type."""
    if isinstance(raw, str) and hint is not str:
        try:
            raw = literal(raw)
        except ProfileError as e:
            raise ProfileError(f"{key}: {e}") from None
    origin = typing.get_origin(hint)
    if origin is tuple:
        (item_type, _ellipsis) = typing.get_args(hint)
        if isinstance(raw, (int, float, str)) and not isinstance(raw, bool):
            raw = (raw,)
        if not isinstance(raw, (list, tuple)):
            raise ProfileError(f"{key}: expected a list of {item_type.__name__}, got {raw!r}")
        return tuple(scalar(key, x, item_type) for x in raw)
    return scalar(key, raw, hint)


def literal(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        if text.lower() in ("true", "false"):
            return text.lower() == "true"
        inner = text[1:-1] if text.startswith("[") and text.endswith("]") else text
        if "," in inner or inner != text:
            parts = [t.strip() for t in inner.split(",")]
            if inner.strip() and any(not t for t in parts):
                raise ProfileError(f"empty entry in the list {text!r}") from None
            return [literal(t) for t in parts if t]
        return text


def scalar(key: str, v: Any, t: type) -> Any:
    if t is bool:
        if isinstance(v, bool):
            return v
    elif t is int:
        if hasattr(v, "item") and not isinstance(v, (list, tuple)):  # numpy scalars from a notebook
            v = v.item()
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        if isinstance(v, int) and not isinstance(v, bool):
            if abs(v) > INT_MAX:
                raise ProfileError(f"{key}: {v} is out of range (an integer setting must be within +-{INT_MAX})")
            return v
    elif t is float:
        if hasattr(v, "item") and not isinstance(v, (list, tuple)):
            v = v.item()
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not math.isfinite(float(v)):
                raise ProfileError(f"{key}: must be a finite number, got {v!r} (a literal this large reads as "
                                   "infinity)" if str(v) in ("inf", "-inf") else f"{key}: must be a finite number, got {v!r}")
            return float(v)
    elif t is str:
        if isinstance(v, str):
            return v
    raise ProfileError(f"{key}: expected {t.__name__}, got {v!r}")
