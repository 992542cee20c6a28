"""argparse value types shared by the CLI modules."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import NoReturn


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


def non_negative_int(name: str) -> Callable[[str], int]:
    """An argparse type for an integer >= 0 (seeds)."""

    def parse(value: str) -> int:
        try:
            n = int(value)
        except ValueError:
            n = -1
        if n < 0:
            raise argparse.ArgumentTypeError(
                f"invalid {name} {value!r}: expected a non-negative integer (0, 1, 2, ...)"
            )
        return n

    return parse


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (and exit code 2).

    argparse prints the whole usage block before the message; the README
    promises one line, which names the command and points to ``--help``.
    """

    def error(self, message: str) -> NoReturn:
        text = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {text} (see {self.prog} --help)\n")
