"""Argument types shared by every sub-command: each failure is a one-line argparse error."""

from __future__ import annotations

import argparse
import math

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import is_decimal


def whole_number(text: str, minimum: int = 0) -> int:
    """An integer ``>= minimum``, in ASCII digits (``int`` also reads other scripts' digits)."""
    if not is_decimal(text.strip().removeprefix("-")):
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}")
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < minimum:
        word = "at least" if minimum else ">="
        raise argparse.ArgumentTypeError(f"must be {word} {minimum}, got {text}")
    return value


def non_negative_int(text: str) -> int:
    """An integer ``>= 0``."""
    return whole_number(text, 0)


def positive_int(text: str) -> int:
    """An integer ``>= 1``."""
    return whole_number(text, 1)


def positive_float(text: str) -> float:
    """A finite number ``> 0``, in ASCII characters."""
    if not text.isascii():
        raise argparse.ArgumentTypeError(f"not a number: {text!r}")
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def duration(text: str) -> float:
    """A trial length in seconds: a finite number of at least one step (:data:`DT`)."""
    value = positive_float(text)
    if value < DT:
        raise argparse.ArgumentTypeError(f"must be at least one step ({DT:g} s), got {text}")
    return value
