"""Every number a command takes, checked in one place: an argparse type that refuses a
value out of its range, naming the range, and that --help states beside the option."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


class Ranged:
    """A whole number or a finite number within ``lo`` and ``hi`` (either may be open)."""

    def __init__(self, kind: type, lo=None, hi=None, lo_open: bool = False):
        self.kind, self.lo, self.hi, self.lo_open = kind, lo, hi, lo_open
        self.__name__ = "whole number" if kind is int else "number"  # argparse's messages

    @property
    def text(self) -> str:
        """The range in words, e.g. ">= 1", "> 0", "0 to 1"."""
        if self.lo is not None and self.hi is not None:
            return f"{self.lo} to {self.hi}"
        return f"{'>' if self.lo_open else '>='} {self.lo}"

    def __call__(self, text: str):
        try:
            x = self.kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {self.__name__}") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        low = self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo)
        if low or (self.hi is not None and x > self.hi):
            raise argparse.ArgumentTypeError(
                f"{text} is out of range: give a {self.__name__} {self.text}"
            )
        return x


COUNT = Ranged(int, 1)  # how many: steps, objects, tables, workers that must exist
WHOLE = Ranged(int, 0)  # a seed, an index, a count that may be none (0: off)
PORT = Ranged(int, 1, 65535)  # a TCP port
POSITIVE = Ranged(float, 0, lo_open=True)  # a scale, a rate, a tolerance that must be > 0
NON_NEGATIVE = Ranged(float, 0)  # a weight or a tolerance that may be 0 (off)
SHARE = Ranged(float, 0, 1)  # a probability


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each option's default, where it has one worth showing."""

    def _get_help_string(self, action):
        text = action.help or ""
        if isinstance(action.type, (Ranged, Interval)):
            text += f" [{action.type.text}]"
        if action.default is None or action.default is False or action.default is argparse.SUPPRESS:
            return text
        if "(default:" in text:  # the help says its default in words
            return text
        return text + " (default: %(default)s)"


def widths_type(text: str) -> tuple[int, ...]:
    """``--widths W1,W2,...`` of train-segmenter."""
    try:
        widths = tuple(int(w) for w in text.split(","))
    except ValueError:
        widths = ()
    if not widths or min(widths) < 1:
        raise argparse.ArgumentTypeError(
            f"{text!r}: give positive whole numbers, comma-separated, e.g. 8,16,32,64,64"
        )
    return widths


class Interval:
    """``LO,HI``: two numbers within ``lo`` and ``hi``, LO <= HI (a range to draw from)."""

    def __init__(self, lo: float, hi: float):
        self.lo, self.hi = lo, hi
        self.text = f"LO,HI within {lo:g} to {hi:g}"
        self.__name__ = "range"

    def __call__(self, text: str) -> tuple[float, float]:
        try:
            a, b = (float(x) for x in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: give two numbers, LO,HI") from None
        if not (self.lo <= a <= b <= self.hi):
            raise argparse.ArgumentTypeError(
                f"{text} is out of range: give LO,HI with {self.lo:g} <= LO <= HI <= {self.hi:g}"
            )
        return a, b


def threads_option(s, default, what: str) -> None:
    s.add_argument(
        "--threads",
        type=COUNT,
        default=default,
        help=f"threads of {what} (1 holds up best when other programs keep a core busy: "
        "docs/recall.md)",
    )


def model_options(s, backend: bool = True, segmenter: bool = True) -> None:
    s.add_argument("--model", type=Path, help="model directory (default: the shipped one)")
    if segmenter:
        s.add_argument(
            "--segmenter",
            default="auto",
            help="how touching objects are told apart: auto (the model directory's "
            "segmenter.safetensors, else the shipped model's), off (the geometric split) "
            "or a segmenter file (multigrasp train-segmenter)",
        )
    if backend:
        s.add_argument(
            "--backend",
            default="auto",
            choices=["auto", "onnx", "torch"],
            help="auto: ONNX Runtime where the model directory has ONNX files (the shipped "
            "one does; multigrasp export --onnx DIR), else PyTorch",
        )
