"""Checks of settings: every number, integer, choice and switch that covermove accepts is checked by one of these.

A :class:`Check` accepts a value (from Python, a TOML scenario, a JSON file) and returns it normalised (``int``,
``float``, ``str``, ``bool``), or refuses it with one sentence: ``"seed must be an integer in 0..4294967295, got
-1"``. The same check reads command-line text (:meth:`Check.text`: ASCII only, ``3_000_000`` for integers,
``inf`` only where the rule admits it) and then checks the value, so a flag and a keyword argument can never
disagree. A bool is never a number here, NaN is never in a range, and a string is never a number in Python.

::

    checks.integer(1, 64)(value, "groups K")         # -> int, or CovermoveError("groups K must be …")
    checks.number(0, 1)(0.5, "random_starts")         # -> 0.5 (closed [0, 1])
    checks.number(0, open_low=True).text("3e-4", "--lr")
    checks.choice("cpu", "cuda")("gpu", "device")    # CovermoveError("device must be one of cpu, cuda, got 'gpu'")
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from covermove.errors import CovermoveError


class Rejected(ValueError):
    """Raised inside a check's ``accept`` or ``read`` for a value or text it refuses; its text, if any, is the
    particular reason (``"a value is listed twice"``), added to the rule in the message."""


def _why(rejected: Rejected) -> str:
    return f" ({rejected})" if str(rejected) else ""


@dataclass(frozen=True)
class Check:
    """A rule (``"a positive integer"``) and how it accepts a value and reads command-line text."""

    rule: str
    accept: Callable[[Any], Any]
    read: Callable[[str], Any] = field(default=lambda text: text)
    options: tuple[str, ...] | None = None  # a choice's options (the command line lists them)
    text_rule: str | None = None  # the rule as text on the command line states it (default: ``rule``)

    def problem(self, value: Any) -> str | None:
        """``"must be <rule>, got <value>"``, or ``None`` if ``value`` passes."""
        try:
            self.accept(value)
        except Rejected as why:
            return f"must be {self.rule}, got {shown(value)}{_why(why)}"
        return None

    def __call__(self, value: Any, what: str = "value") -> Any:
        """``value`` normalised, or ``CovermoveError("<what> must be <rule>, got <value>")``."""
        try:
            return self.accept(value)
        except Rejected as why:
            raise CovermoveError(f"{what} must be {self.rule}, got {shown(value)}{_why(why)}") from None

    def text(self, text: str, what: str = "value") -> Any:
        """The value command-line ``text`` spells, checked; ``CovermoveError("<what>: expected <rule>, got '…'")``."""
        try:
            return self.accept(self.read(text))
        except Rejected as why:
            rule = self.text_rule or self.rule
            raise CovermoveError(f"{what}: expected {rule}, got {quoted(text)}{_why(why)}") from None


# --------------------------------------------------------------------------- the checks


def integer(low: int | None = None, high: int | None = None) -> Check:
    """An integer in ``low..high`` (either end open when ``None``); text in ASCII digits, ``_`` allowed."""

    def accept(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise Rejected
        if (low is not None and value < low) or (high is not None and value > high):
            raise Rejected
        return int(value)

    return Check(_integer_rule(low, high), accept, _read_integer)


def number(
    low: float | None = None,
    high: float | None = None,
    *,
    open_low: bool = False,
    open_high: bool = False,
    infinite: bool = False,
) -> Check:
    """A real number in ``[low, high]`` (``open_low``/``open_high``: the end excluded); finite unless ``infinite``
    (then ``inf`` itself passes where the range admits it). Integers are accepted and become floats."""

    def accept(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise Rejected
        try:
            x = float(value)
        except OverflowError:  # an integer beyond the float range
            raise Rejected from None
        if math.isnan(x) or (math.isinf(x) and not infinite):
            raise Rejected
        if low is not None and (x < low or (open_low and x == low)):
            raise Rejected
        if high is not None and (x > high or (open_high and x == high)):
            raise Rejected
        return x

    return Check(_number_rule(low, high, open_low, open_high, infinite), accept, _read_number)


def choice(*options: str) -> Check:
    """One of ``options`` (strings)."""

    def accept(value: Any) -> str:
        if not isinstance(value, str) or value not in options:
            raise Rejected
        return value

    return Check(f"one of {', '.join(options)}", accept, options=options)


def switch(on: str = "on", off: str = "off") -> Check:
    """``True`` or ``False``; on the command line ``on`` or ``off`` (or the words given)."""

    def accept(value: Any) -> bool:
        if not isinstance(value, bool):
            raise Rejected
        return value

    def read(text: str) -> bool:
        if text not in (on, off):
            raise Rejected
        return text == on

    return Check("true or false", accept, read, text_rule=f"{on} or {off}")


def text(nonempty: bool = True) -> Check:
    """A string (non-empty unless ``nonempty`` is false)."""

    def accept(value: Any) -> str:
        if not isinstance(value, str) or (nonempty and not value):
            raise Rejected
        return value

    return Check("a non-empty string" if nonempty else "a string", accept)


def optional(check: Check, none: str = "null") -> Check:
    """``check``, or ``None`` (``none`` says what ``None`` means in the rule, e.g. ``"null: the scenario's"``)."""

    def accept(value: Any) -> Any:
        return None if value is None else check.accept(value)

    return Check(f"{check.rule} or {none}", accept, check.read, check.options, check.text_rule or check.rule)


def several(check: Check, *, distinct: bool = True, minimum: int = 1) -> Check:
    """A list (or tuple) of values that each pass ``check`` (distinct unless told otherwise), as a tuple; text is
    comma-separated."""

    def accept(value: Any) -> tuple[Any, ...]:
        if not isinstance(value, list | tuple) or len(value) < minimum:
            raise Rejected
        out = tuple(check.accept(v) for v in value)
        if distinct and len(set(out)) != len(out):
            raise Rejected("a value is listed twice")
        return out

    def read(text: str) -> list[Any]:
        return [check.read(part.strip()) for part in text.split(",")]

    rule = f"a list of {'distinct ' if distinct else ''}values, each {check.rule}"
    return Check(rule, accept, read)


def finite(value: Any) -> bool:
    """Whether ``value`` is a finite real number (and not a bool)."""
    return NUMBER.problem(value) is None


# --------------------------------------------------------------------------- reading text, showing values


def _read_integer(text: str) -> int:
    stripped = text.strip().replace("_", "")
    digits = stripped.lstrip("+-")
    if not (stripped.isascii() and digits.isdigit() and len(stripped) - len(digits) <= 1) or len(digits) > 30:
        raise Rejected
    return int(stripped)


def _read_number(text: str) -> float:
    stripped = text.strip()
    if not stripped.isascii():
        raise Rejected
    try:
        return float(stripped)
    except ValueError:
        raise Rejected from None


def shown(value: Any, limit: int = 40) -> str:
    """A bad value as a message shows it: ``repr`` cut to ``limit`` characters, a container by its type only."""
    if isinstance(value, list | tuple) and len(value) <= 8 and all(isinstance(v, int | float | str) for v in value):
        text = repr(list(value))
        if len(text) <= limit:
            return text
    if isinstance(value, list | tuple | dict | set):
        return f"a {type(value).__name__}"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def quoted(text: str, limit: int = 60) -> str:
    """Command-line text as a message shows it: ASCII-escaped, quoted, cut to ``limit`` characters."""
    cut = text if len(text) <= limit else text[: limit - 1] + "…"
    return ascii(cut)


def _integer_rule(low: int | None, high: int | None) -> str:
    if low is not None and high is not None:
        return f"an integer in {low}..{high}"
    if low == 1:
        return "a positive integer"
    if low == 0:
        return "a non-negative integer"
    if low is not None:
        return f"an integer at least {low}"
    return "an integer" if high is None else f"an integer at most {high}"


def _number_rule(low: float | None, high: float | None, open_low: bool, open_high: bool, infinite: bool) -> str:
    kind = "a number" if infinite else "a finite number"
    if low is not None and high is not None:
        left, right = "(" if open_low else "[", ")" if open_high else "]"
        return f"{kind} in {left}{low:g}, {high:g}{right}"
    if low == 0:
        return f"a positive {kind[2:]}" if open_low else f"a non-negative {kind[2:]}"
    if low is not None:
        return f"{kind} {'above' if open_low else 'at least'} {low:g}"
    if high is not None:
        return f"{kind} {'below' if open_high else 'at most'} {high:g}"
    return kind


# --------------------------------------------------------------------------- the common ones

NUMBER = number()
"""Any finite real number."""
POSITIVE = number(0, open_low=True)
"""A finite number above 0."""
NON_NEGATIVE = number(0)
"""A finite number at least 0."""
FRACTION = number(0, 1)
"""A number in [0, 1]."""
COUNT = integer(0)
"""A non-negative integer."""
POSITIVE_INTEGER = integer(1)
"""An integer at least 1."""
SEED = integer(0, 2**32 - 1)
"""A random seed (numpy's and torch's range)."""
