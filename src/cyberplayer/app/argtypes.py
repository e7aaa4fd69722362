"""Argument types shared by every sub-command: each failure is a one-line argparse error."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from typing import Any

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


def seed32(text: str) -> int:
    """An integer in [0, 2**32): a seed that scikit-learn's estimators take (k-means)."""
    value = whole_number(text, 0)
    if value >= 2**32:
        raise argparse.ArgumentTypeError(f"must be below 2**32 = {2**32}, got {text}")
    return value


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


class DeprecatedFlag(argparse.Action):
    """An old spelling of a flag, kept for one version: it stores into the new flag's
    destination and prints one ``warning:`` line naming the new spelling."""

    def __init__(self, *args: Any, new: str, **kwargs: Any) -> None:
        self.new = new
        super().__init__(*args, **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        print(
            f"warning: {option_string} is deprecated here; use {self.new} (the old spelling "
            "goes in the next version)",
            file=sys.stderr,
        )
        setattr(namespace, self.dest, values)


def training_preset(text: str) -> str:
    """A training preset's name; an old name prints one ``warning:`` line naming the new."""
    from cyberplayer.learn.preset_names import PRESET_ALGORITHMS as PRESETS
    from cyberplayer.learn.preset_names import RENAMED_PRESETS

    if text in RENAMED_PRESETS:
        print(
            f"warning: training preset {text!r} is now called {RENAMED_PRESETS[text]!r} "
            "(the old name goes in the next version)",
            file=sys.stderr,
        )
        return RENAMED_PRESETS[text]
    if text not in PRESETS:
        raise argparse.ArgumentTypeError(
            f"unknown training preset {text!r}; choose one of {', '.join(PRESETS)}"
        )
    return text
