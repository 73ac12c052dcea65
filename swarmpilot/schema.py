"""Strict pydantic base for validated configuration, and one-line formatting of its errors."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError

# Strict scalars: YAML strings are never silently turned into numbers or booleans.
Float = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]
Vec3 = Annotated[tuple[Float, ...], Field(min_length=3, max_length=3)]  # [x, y, z]


class StrictModel(BaseModel):
    """Frozen, no unknown keys, no NaN or infinity."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


_MESSAGES = {
    "extra_forbidden": "unknown key",
    "missing": "required key is missing",
    "finite_number": "must be a finite number",
    "float_type": "must be a number",
    "int_type": "must be an integer",
    "bool_type": "must be true or false",
    "string_type": "must be a string",
    "tuple_type": "must be a list",
    "list_type": "must be a list",
    "dict_type": "must be a mapping",
    "model_type": "must be a mapping",
    "model_attributes_type": "must be a mapping",
    "too_short": "has too few elements",
    "too_long": "has too many elements",
}


def field_path(loc: tuple[Any, ...]) -> str:
    """('obstacles', 3, 'box', 'max_m') -> 'obstacles[3].box.max_m'."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif str(part).startswith(("function-", "tagged-union[", "union[")):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out


def first_error_line(exc: ValidationError, prefix: str = "") -> str:
    """The first validation error as 'path: problem' (pydantic's wording for custom checks)."""
    err = exc.errors(include_url=False)[0]
    path = field_path(tuple(err["loc"]))
    if prefix:
        path = f"{prefix}.{path}" if path else prefix
    etype = err["type"]
    bounds = {"greater_than": ("gt", ">"), "greater_than_equal": ("ge", ">="),
              "less_than": ("lt", "<"), "less_than_equal": ("le", "<=")}
    if etype in bounds:
        key, op = bounds[etype]
        msg = f"must be {op} {err['ctx'][key]}, got {err.get('input')!r}"
    elif etype == "value_error":
        msg = str(err.get("ctx", {}).get("error", err["msg"]))
    else:
        msg = _MESSAGES.get(etype, err["msg"])
        if etype in ("float_type", "int_type", "bool_type", "string_type", "dict_type", "model_type",
                     "tuple_type", "list_type", "model_attributes_type"):
            msg += f", got {type(err.get('input')).__name__}"
        elif etype in ("too_short", "too_long") and "ctx" in err:
            ctx = err["ctx"]
            want = f"at least {ctx.get('min_length')}" if etype == "too_short" else f"at most {ctx.get('max_length')}"
            msg = f"must have {want} elements, got {ctx.get('actual_length')}"
    return f"{path}: {msg}" if path else msg
