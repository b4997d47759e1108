"""argparse types shared by the sub-commands: a bad value is argparse's one-line error (exit 2),
before any work starts or any folder is made."""
from __future__ import annotations

import argparse
import contextlib

MAX_SEED = 2 ** 32 - 1  # numpy's SeedSequence and scikit-learn's random_state take 0 .. 2**32 - 1


def add_subcommands(sub, prefix: str, names) -> None:
    """Add each ``{prefix}{name}`` module's parser to the subparsers ``sub``, skipping a module that
    has not landed (a workflow not built yet) but not one whose own imports fail."""
    import importlib

    for name in names:
        try:
            module = importlib.import_module(f"{prefix}{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{prefix}{name}":
                continue
            raise
        module.add_parser(sub)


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


# ---------------------------------------------------------------------------------------------
# options every command takes, before or after its name: ``curbside -v info f.laz`` and
# ``curbside info -v f.laz`` are the same run

COMMON_TITLE = "common options (before or after the command)"


def add_common_options(parser, top: bool = False) -> None:
    """Add -v/-q/--json/--report/--config to ``parser``.

    On the top-level parser (``top``) they carry their defaults; on a sub-command's parser they
    default to ``argparse.SUPPRESS``, so an option left out after the command does not overwrite
    one given before it. -v after the command counts into ``verbose_after`` (added to ``verbose``
    by :func:`merge_common`). A command's own option of the same name wins: it is not added."""
    taken = parser._option_string_actions  # argparse keeps no public list of a parser's option strings
    group = parser.add_argument_group(COMMON_TITLE)

    def add(*flags, **kwargs):
        if any(flag in taken for flag in flags):
            return
        if not top:
            kwargs["default"] = argparse.SUPPRESS
        group.add_argument(*flags, **kwargs)

    add("-v", "--verbose", action="count", default=0, dest="verbose" if top else "verbose_after",
        help="more log output (-vv for debug)")
    add("-q", "--quiet", action="store_true", default=False,
        help="log errors only: no warnings, no progress lines (the summary still prints)")
    add("--json", action="store_true", default=False,
        help="print the summary as one JSON object on stdout (the human lines go to stderr)")
    add("--report", action="store_true", default=False,
        help="after a successful run, build the HTML report of the output (curbside.report.build_report)")
    add("--config", dest="config_file", metavar="FILE", default=None,
        help="read option values from a YAML or JSON file by their declared names (e.g. csf_cloth_resolution: "
             "0.5, or csf: {cloth_resolution: 0.5}); options on the command line win")


def merge_common(args) -> None:
    """Fold the common options given after the command into the top-level ones."""
    args.verbose = int(getattr(args, "verbose", 0) or 0) + int(vars(args).pop("verbose_after", 0) or 0)
    for name, default in (("quiet", False), ("json", False), ("report", False), ("config_file", None)):
        if not hasattr(args, name):
            setattr(args, name, default)


# ---------------------------------------------------------------------------------------------
# one summary channel: human lines normally, one JSON object on stdout with --json


def emit_summary(args, data: dict, text: str | None = None) -> None:
    """Report a command's summary.

    Without --json, ``text`` is printed (nothing when None). With --json the ``data`` is merged
    into the one JSON object ``curbside`` prints when the command returns (with the command,
    its exit code and the outputs it wrote), so a command may call this more than once."""
    if getattr(args, "json", False):
        vars(args).setdefault("_summary", {}).update(data)
    elif text is not None:
        print(text)


def summary_of(args) -> dict:
    """What the command passed to :func:`emit_summary` so far."""
    return dict(getattr(args, "_summary", {}) or {})


# Where commands name what they write: positional OUT, --out DIR or PREFIX, and side products.
_OUTPUT_ATTRS = ("output", "out", "dtm", "output_coast")


def declared_outputs(args) -> list[str]:
    """The output paths a command was given (``output``, ``--out``, ``--dtm`` ...; the last of
    ``paths`` for commands taking ``IN... OUT``), whether or not they exist yet."""
    found: list[str] = []
    for name in _OUTPUT_ATTRS:
        value = getattr(args, name, None)
        if isinstance(value, (str, bytes)) or hasattr(value, "__fspath__"):
            found.append(str(value))
    paths = getattr(args, "paths", None)
    if paths and not found:
        found.append(str(paths[-1]))
    return found


def written_outputs(args) -> list[str]:
    """The declared outputs that exist after the run; a report prefix (``--out PREFIX``) stands
    for the files it begins (PREFIX.json, PREFIX.png)."""
    from pathlib import Path

    written: list[str] = []
    for name in declared_outputs(args):
        path = Path(name)
        if path.exists():
            written.append(str(path))
        elif path.parent.is_dir():
            written += sorted(str(p) for p in path.parent.glob(path.name + ".*") if p.is_file())
    return written


def json_default(value):
    """JSON for what json does not know: numpy scalars and arrays, paths, CRSs (as text)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


# ---------------------------------------------------------------------------------------------
# --config FILE: option values by their declared names


def load_config(path) -> dict:
    """The mapping in a YAML (.yaml/.yml) or JSON file; a ParameterError names what is wrong."""
    import json
    from pathlib import Path

    from ..errors import ParameterError

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"--config {path}: cannot read it ({exc.strerror or exc})") from None
    is_yaml = path.suffix.lower() in (".yaml", ".yml")
    if is_yaml:
        try:
            import yaml
        except ImportError:
            raise ParameterError(f"--config {path}: reading YAML needs PyYAML (pip install pyyaml); "
                                 "or write the options as a .json file") from None
    syntax_errors = (ValueError, yaml.YAMLError) if is_yaml else (ValueError,)  # JSONDecodeError is a ValueError
    try:
        data = yaml.safe_load(text) if is_yaml else json.loads(text)
    except syntax_errors as exc:
        kind = "YAML" if is_yaml else "JSON"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ParameterError(f"--config {path}: not valid {kind} ({first})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParameterError(f"--config {path}: the file must hold a mapping of option names to values, "
                             f"not a {type(data).__name__}")
    return data


def _flatten(data: dict, prefix: str = "") -> dict:
    flat: dict = {}
    for key, value in data.items():
        name = prefix + str(key).lstrip("-").replace("-", "_")
        if isinstance(value, dict):
            flat.update(_flatten(value, name + "_"))  # csf: {cloth_resolution: 1} -> csf_cloth_resolution
        else:
            flat[name] = value
    return flat


def apply_config(parser, data: dict, source) -> None:
    """Make the values of ``data`` the defaults of ``parser``'s options, so what the command line
    gives still wins. Keys are the options' declared names (``csf_cloth_resolution``, or
    ``--csf-cloth-resolution``; a nested ``csf: {cloth_resolution: ...}`` too)."""
    import difflib

    from ..errors import ParameterError

    common = ("help", "verbose_after", "quiet", "json", "report", "config_file")  # how to run, not what to compute
    actions = {a.dest: a for a in parser._actions if a.option_strings and a.dest not in common}
    defaults = {}
    for key, value in _flatten(data).items():
        action = actions.get(key)
        if action is None:
            close = difflib.get_close_matches(key, list(actions), n=1)
            hint = f"; did you mean {close[0]}?" if close else f"; {parser.prog} takes: {', '.join(sorted(actions))}"
            raise ParameterError(f"--config {source}: {key!r} is not an option of {parser.prog}{hint}")
        defaults[key] = _config_value(action, value, source, key)
    parser.set_defaults(**defaults)


def _config_value(action, value, source, key):
    from ..errors import ParameterError

    if action.type is not None and value is not None and not isinstance(value, (list, bool)):
        try:
            value = action.type(value if isinstance(value, str) else str(value))
        except (argparse.ArgumentTypeError, TypeError, ValueError) as exc:
            raise ParameterError(f"--config {source}: {key} = {value!r}: {exc}") from None
    if action.choices is not None and value not in action.choices:
        raise ParameterError(f"--config {source}: {key} = {value!r}: choose from {', '.join(map(str, action.choices))}")
    return value


# ---------------------------------------------------------------------------------------------
# "-" as an input: the file comes on standard input, its format named by --format


def input_format(name: str | None) -> str | None:
    """The registry's format for what a user types after --format: a format (``las``, ``copc``)
    or an extension (``laz``, ``.bin``, ``copc.laz``)."""
    from ..io.summary import resolve_format

    return resolve_format(name)


@contextlib.contextmanager
def input_path(name: str, format: str | None = None, stream=None):
    """Yield ``(path, format)`` to read the input argument ``name``.

    ``-`` copies standard input (``stream``, default ``sys.stdin.buffer``) to a temporary file,
    removed on the way out, and needs ``format``: the readers seek (LAZ keeps its chunk table
    at the end), which a pipe cannot. Any other name is yielded as it is. For a command that
    reads one file: ``with input_path(args.input, args.format) as (path, fmt): curbside.read(path, fmt)``."""
    import shutil
    import sys
    import tempfile
    from pathlib import Path

    from ..errors import InputFileError

    fmt = input_format(format)
    if name != "-":
        yield Path(name), fmt
        return
    if fmt is None:
        raise InputFileError("reading a point cloud from standard input (-) needs its format: add --format "
                             "(las, laz, copc, ply, pcd, xyz, kitti, ...)")
    if fmt == "rosbag":
        raise InputFileError("a ROS bag is a folder (or several files); it cannot come on standard input: name it")
    stream = sys.stdin.buffer if stream is None else stream
    with tempfile.TemporaryDirectory(prefix="curbside-stdin-") as folder:
        spooled = Path(folder) / "stdin"
        with open(spooled, "wb") as out:
            shutil.copyfileobj(stream, out, 1 << 20)
        if spooled.stat().st_size == 0:
            raise InputFileError("standard input is empty: pipe a point-cloud file into the command (... | curbside info -)")
        yield spooled, fmt
