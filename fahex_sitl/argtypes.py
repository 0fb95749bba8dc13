"""The command line's argument types and parser, shared by ``fahex-sitl`` (:mod:`fahex_sitl.cli`), the ``run``
command's options (:mod:`fahex_sitl.sitl.process.run_args`) and the scripts in ``tools/``: a mistake is one line
``error: …`` (exit status 2), never the usage.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["OneLineParser", "positive_int", "seed_int", "finite_float", "positive_float", "spread_fraction"]


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a mistake on the command line is one line on stderr (and exit status 2), not the usage."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def _int_at_least(text: str, low: int) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
    if n < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}, got {n}")
    return n


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1)


def seed_int(text: str) -> int:
    """argparse type: a random seed, an integer >= 0 (numpy's generators refuse negative seeds)."""
    return _int_at_least(text, 0)


def _float_where(text: str, ok, expected: str, must: str) -> float:
    """``float(text)`` if it is finite and ``ok(x)``; else an argparse error: "expected {expected}" for text that
    is not a number, "must be {must}" for a number out of range."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if not (math.isfinite(x) and ok(x)):
        raise argparse.ArgumentTypeError(f"must be {must}, got {text}")
    return x


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    return _float_where(text, lambda x: True, "a number", "a finite number")


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _float_where(text, lambda x: x > 0.0, "a number > 0", "a finite number > 0")


def spread_fraction(text: str) -> float:
    """argparse type: a relative half-width 0 <= s < 1 (s >= 1 would draw zero or negative masses)."""
    return _float_where(text, lambda x: 0.0 <= x < 1.0, "a number in [0, 1)",
                        "in [0, 1) (a spread >= 1 draws zero or negative masses)")
