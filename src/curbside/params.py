"""Stage parameters declared once, in a frozen dataclass, drive the Python call and the CLI.

A field's ``metadata`` may carry ``help`` (shown by ``--help``), ``choices`` (the values a text option takes) and ``range`` ``(lo, hi)``
(checked by :func:`validate`, either bound may be None), in the spirit of PDAL's ``addArgs``.

    @dataclass(frozen=True)
    class CSFParams:
        cloth_resolution: float = field(default=0.5, metadata={"help": "cloth grid spacing, m", "range": (0, None)})
        def __post_init__(self): validate(self)
"""
from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any

from .errors import ParameterError


def validate(params) -> None:
    """Raise ParameterError for any field outside its declared ``range`` (exclusive 0 lower bound allowed)."""
    for f in dataclasses.fields(params):
        rng = f.metadata.get("range")
        if rng is None:
            continue
        value = getattr(params, f.name)
        if value is None:
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"{type(params).__name__}.{f.name} = {value!r}: must be a finite number")
        lo, hi = rng
        strict_lo = f.metadata.get("strict_lower", lo == 0)
        if (lo is not None and (value < lo or (strict_lo and value == lo))) or (hi is not None and value > hi):
            bounds = [f"{'>' if strict_lo else '>='} {lo}"] if lo is not None else []
            bounds += [f"<= {hi}"] if hi is not None else []
            raise ParameterError(f"{type(params).__name__}.{f.name} = {value!r} is out of range: must be {' and '.join(bounds)}")


def _option(name: str, prefix: str) -> str:
    return "--" + (prefix + name).replace("_", "-")


def add_arguments(parser: argparse.ArgumentParser, cls, prefix: str = "", only_given: bool = False) -> None:
    """Add one ``--option`` per dataclass field, typed and defaulted from the declaration.

    ``only_given``: an option left out is absent from the parsed namespace (its default still shown in
    the help), so a caller can tell an option given at its default value from one not given at all;
    :func:`from_args` fills the absent ones from the declaration."""
    group = parser.add_argument_group(f"{cls.__name__} ({(cls.__doc__ or '').strip().splitlines()[0] if cls.__doc__ else ''})")
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        help_ = f.metadata.get("help", "")
        kind = f.type if isinstance(f.type, type) else {"float": float, "int": int, "bool": bool, "str": str}.get(str(f.type), str)
        given = argparse.SUPPRESS if only_given else default
        if kind is bool:
            group.add_argument(_option(f.name, prefix), dest=prefix + f.name, action=argparse.BooleanOptionalAction,
                               default=given, help=f"{help_} (default {default})")
        else:
            choices = f.metadata.get("choices")  # argparse names the option and the choices itself
            group.add_argument(_option(f.name, prefix), dest=prefix + f.name, type=kind, default=given,
                               choices=tuple(choices) if choices else None,
                               metavar=None if choices else f.name.upper(), help=f"{help_} (default {default})")


def from_args(cls, args: argparse.Namespace, prefix: str = "") -> Any:
    """Build ``cls`` from parsed arguments (validation happens in the dataclass)."""
    kwargs = {f.name: getattr(args, prefix + f.name) for f in dataclasses.fields(cls) if hasattr(args, prefix + f.name)}
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        # At the command line the value came from an option: name the option, not the field.
        message = str(exc)
        for f in dataclasses.fields(cls):
            field_name = f"{cls.__name__}.{f.name} = "
            if message.startswith(field_name):
                raise ParameterError(f"{_option(f.name, prefix)} {message[len(field_name):]}") from None
        raise


# ---------------------------------------------------------------------------------------------
# run budget: the work and memory a parameter implies, estimated before anything is allocated

# Share of physical memory a run may plan to use when no --max-memory is given: the rest is for
# the OS, the file cache and the other programs of a shared machine.
MEMORY_SHARE = 0.5
_memory_limit: list[int] = []  # set by --max-memory (or CURBSIDE_MAX_MEMORY); empty = the default share


def parse_size(text: str) -> int:
    """Bytes of a size such as ``8G``, ``512M``, ``2.5GiB`` or ``1000000`` (bytes)."""
    units = {"": 1, "B": 1, "K": 2 ** 10, "M": 2 ** 20, "G": 2 ** 30, "T": 2 ** 40}
    raw = str(text).strip().upper().replace("IB", "").rstrip("B") or "0"
    number, unit = (raw[:-1], raw[-1]) if raw[-1] in units and not raw[-1].isdigit() else (raw, "")
    try:
        value = float(number) * units[unit]
    except (ValueError, KeyError):
        raise ParameterError(f"memory size {text!r} is not a size; write it as 8G, 512M or a number of bytes") from None
    if not math.isfinite(value) or value <= 0:
        raise ParameterError(f"memory size {text!r} must be a positive size such as 8G or 512M")
    return int(value)


def physical_memory() -> int:
    """Bytes of physical memory of this machine (8 GiB where the OS does not say)."""
    import os

    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8 * 2 ** 30


def set_memory_limit(size) -> None:
    """Set the run's memory limit (bytes, or a size text such as ``8G``); None restores the default."""
    _memory_limit.clear()
    if size is not None:
        _memory_limit.append(parse_size(size) if isinstance(size, str) else int(size))


def memory_limit() -> int:
    """The run's memory limit in bytes: --max-memory, else CURBSIDE_MAX_MEMORY, else a share of RAM."""
    import os

    if _memory_limit:
        return _memory_limit[0]
    if os.environ.get("CURBSIDE_MAX_MEMORY"):
        return parse_size(os.environ["CURBSIDE_MAX_MEMORY"])
    return int(MEMORY_SHARE * physical_memory())


def format_bytes(n: float) -> str:
    """``n`` bytes in the largest binary unit that keeps it at least 1 ("1.5 GiB")."""
    for unit, size in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} bytes"


def check_memory(estimate: float, what: str, fix: str) -> None:
    """Refuse a run whose estimated memory passes the limit, before it allocates: ``what`` says what
    needs it ("a 1e-09 m histogram bin over 40 m of height: 4e10 bins"), ``fix`` how to shrink it."""
    from .errors import RunBudgetError

    limit = memory_limit()
    if estimate > limit:
        raise RunBudgetError(f"{what} needs about {format_bytes(estimate)}, more than the memory limit of "
                             f"{format_bytes(limit)} (--max-memory); {fix}")


# Elementary steps (a point tested against a plane, a particle moved) one run may plan: about a
# quarter of an hour of compiled code. Past it the parameters are a mistake, not a job.
MAX_WORK = 2e10
STEPS_PER_SECOND = 2e7  # measured: the plane kernel tests about 1.4e7 points a second on a shared core


def check_work(steps: float, what: str, fix: str, limit: float = MAX_WORK) -> None:
    """Refuse a run whose estimated number of elementary steps passes ``limit``, saying how long it
    would take.

    Parameters
    ----------
    steps : float
        Estimated elementary steps of the run.
    what : str
        What the run is, for the message.
    fix : str
        How to make it smaller, for the message.
    limit : float
        Most steps allowed.

    Raises
    ------
    RunBudgetError
        When ``steps`` exceeds ``limit``.
    """
    from .errors import RunBudgetError

    if steps > limit:
        seconds = steps / STEPS_PER_SECOND
        took = f"{seconds / 3600:.0f} hours" if seconds > 7200 else f"{seconds / 60:.0f} minutes"
        raise RunBudgetError(f"{what} is about {steps:.1e} steps (roughly {took}), more than a run is allowed "
                             f"({limit:.0e}); {fix}")
