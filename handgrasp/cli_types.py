"""argparse value types shared by the CLI modules."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def positive_int(name: str) -> Callable[[str], int]:
    """An argparse type for an integer >= 1."""

    def parse(value: str) -> int:
        try:
            n = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"invalid {name} {value!r}: expected a positive integer"
            ) from None
        if n < 1:
            raise argparse.ArgumentTypeError(f"invalid {name} {value!r}: expected >= 1")
        return n

    return parse


def positive_float(name: str, valid: str = "expected a positive number") -> Callable[[str], float]:
    """An argparse type for a positive finite number, with the message for bad values."""

    def parse(value: str) -> float:
        try:
            x = float(value)
        except ValueError:
            x = math.nan
        if not math.isfinite(x) or x <= 0.0:
            raise argparse.ArgumentTypeError(f"invalid {name} {value!r}: {valid}")
        return x

    return parse
