"""Option objects that state and enforce their own rules.

An options dataclass (`quatanim.resample.ResampleOptions`, `quatanim.retime.RetimeOptions`)
declares each field with `option`: its command-line flag, help text, type and range. That
one declaration serves the library (`check_fields`, called from ``__post_init__``, raises
`OptionError` for a value out of range) and the command line (`quatanim.cli` builds its
click options from `specs`). Rules between fields (options that exclude each other) live
in the dataclass's own ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from quatanim.errors import OptionError


@dataclass(frozen=True)
class OptionSpec:
    """How one field is set on the command line and what values it takes.

    `kind` is the value type (float, int, str or bool: a flag); `choices` the allowed
    strings; `minimum` / `maximum` the range (`minimum_open`: the minimum itself is
    excluded); `default_text` what ``--help`` shows as the default when the field's default
    (None) stands for something else.
    """

    flag: str
    help: str
    kind: type
    choices: tuple[str, ...] | None = None
    minimum: float | None = None
    minimum_open: bool = False
    maximum: float | None = None
    default_text: str | None = None

    def range_text(self) -> str:
        op = ">" if self.minimum_open else ">="
        lo = "" if self.minimum is None else f"{op} {self.minimum:g}"
        hi = "" if self.maximum is None else f"<= {self.maximum:g}"
        return " and ".join(p for p in (lo, hi) if p)

    def problem(self, value: Any) -> str | None:
        """What is wrong with `value` (None: nothing)."""
        if value is None or self.kind is bool:
            return None
        if self.choices is not None:
            if value not in self.choices:
                return f"expected one of {', '.join(self.choices)}"
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected a number, got {type(value).__name__}"
        if self.kind is int and value != int(value):
            return "expected a whole number"
        low_ok = (
            self.minimum is None
            or value > self.minimum
            or (value == self.minimum and not self.minimum_open)
        )
        high_ok = self.maximum is None or value <= self.maximum
        if not (low_ok and high_ok) or value != value:
            return f"expected {self.range_text()}"
        return None


def option(
    flag: str,
    help: str,
    default: Any,
    *,
    kind: type,
    choices: tuple[str, ...] | None = None,
    minimum: float | None = None,
    minimum_open: bool = False,
    maximum: float | None = None,
    default_text: str | None = None,
) -> Any:
    """A dataclass field with its `OptionSpec`."""
    spec = OptionSpec(flag, help, kind, choices, minimum, minimum_open, maximum, default_text)
    return field(default=default, metadata={"option": spec})


def specs(cls: Any) -> list[tuple[str, Any, OptionSpec]]:
    """(field name, default, spec) of every option field of dataclass `cls`, in order."""
    return [
        (f.name, f.default, f.metadata["option"])
        for f in dataclasses.fields(cls)
        if "option" in f.metadata
    ]


def check_fields(obj: Any) -> None:
    """Raise `OptionError` for the first option field of `obj` out of its range."""
    for name, _, spec in specs(type(obj)):
        value = getattr(obj, name)
        problem = spec.problem(value)
        if problem is not None:
            raise OptionError(f"{spec.flag} {value!r}: {problem}")


def as_dict(obj: Any) -> dict[str, Any]:
    """The option fields of `obj` by name (stable order: the declaration's)."""
    return {name: getattr(obj, name) for name, _, _ in specs(type(obj))}
