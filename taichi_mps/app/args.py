"""Argument-parsing helpers shared by the command-line front ends."""
import argparse
import math
import signal
import sys

from ..backend import ARCHS, PRECISIONS
from ..errors import UsageError


class Interrupted(BaseException):
    """A stop signal before the run loop took over the signals (raised by the command line's
    handler, :mod:`.cli`; the sweep stops its runs on it).  A BaseException, like
    KeyboardInterrupt: no ``except Exception`` takes a stop for a failure."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class Parser(argparse.ArgumentParser):
    """argparse whose errors raise :class:`~taichi_mps.errors.UsageError` (exit 2, one message)."""

    def error(self, message):
        self.print_usage(sys.stderr)
        raise UsageError(message)


def positive(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number")
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive number")
    return v


def non_negative(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number")
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number >= 0")
    return v


def backend_args(p):
    p.add_argument("--arch", default="cpu", choices=ARCHS,
                   help="Taichi backend (default cpu; vulkan and metal are refused, README: Performance)")
    p.add_argument("--precision", default="f64", choices=PRECISIONS, help="floating point (default f64)")
