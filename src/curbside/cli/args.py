"""argparse types shared by the sub-commands: a bad value is argparse's one-line error (exit 2),
before any work starts or any folder is made."""
from __future__ import annotations

import argparse

MAX_SEED = 2 ** 32 - 1  # numpy's SeedSequence and scikit-learn's random_state take 0 .. 2**32 - 1


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def seed(text: str) -> int:
    """A random seed: a whole number from 0 to 2**32 - 1."""
    value = _int(text)
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"seed {value} is out of range: use a whole number from 0 to {MAX_SEED}")
    return value


def count(text: str) -> int:
    """A count that may be zero."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative: use 0 or more")
    return value


def positive(text: str) -> int:
    """A count of at least one."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is out of range: use 1 or more")
    return value


# Most worker processes a command starts, whatever --workers says: each worker holds a frame and
# its intermediate arrays (a few hundred MB), so more workers than cores only cost memory.
MAX_WORKERS = 256


def workers(text: str) -> int:
    """A worker count: 1 to MAX_WORKERS (the pool itself never starts more than there are cores)."""
    value = positive(text)
    if value > MAX_WORKERS:
        raise argparse.ArgumentTypeError(f"{value} workers is out of range: use 1 to {MAX_WORKERS} "
                                         "(more workers than CPU cores only cost memory)")
    return value


def memory_size(text: str) -> int:
    """A memory size such as 8G, 512M or a number of bytes."""
    from ..errors import ParameterError
    from ..params import parse_size

    try:
        return parse_size(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_max_memory(parser) -> None:
    """``--max-memory SIZE``: a run whose estimated size passes it is refused before it allocates."""
    from ..params import MEMORY_SHARE

    parser.add_argument("--max-memory", type=memory_size, default=None, metavar="SIZE",
                        help=f"refuse a run estimated to need more memory than this (e.g. 8G; default "
                             f"{int(100 * MEMORY_SHARE)} %% of RAM, or CURBSIDE_MAX_MEMORY)")


def apply_max_memory(args) -> None:
    """Set the memory limit of this run from ``--max-memory`` (the default where it is not given)."""
    from ..params import set_memory_limit

    set_memory_limit(getattr(args, "max_memory", None))
