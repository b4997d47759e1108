"""``curbside`` entry point.

Each sub-command lives in its own module ``curbside.cli.<name>`` with ``add_parser(subparsers)``
and ``run(args) -> int``; they are imported only to build the parser, and their heavy imports
happen inside ``run`` so ``curbside --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from .. import __version__
from ..errors import CurbsideError, Interrupted

COMMANDS = ["info", "convert", "simulate", "ground", "roads", "objects", "markings", "register", "harmonise", "dtm",
            "detect", "track", "monitor", "evaluate", "report", "pipeline", "demo"]


class _Parser(argparse.ArgumentParser):
    """A usage error is one line that names the problem and where the options are listed, not the
    usage block (which runs to forty lines for ``simulate``); exit code 2 as argparse's own."""

    def error(self, message: str):
        """Exit 2 with the one-line message."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``curbside`` parser: common options and every command that has landed."""
    from .args import add_common_options, add_subcommands

    parser = _Parser(prog="curbside", description="Street LiDAR to maps people use.")
    parser.add_argument("--version", action="version", version=f"curbside {__version__}")
    add_common_options(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_subcommands(sub, "curbside.cli.", COMMANDS)
    if "roads" in sub.choices:  # its nested train command, dispatched by _nested_command
        sub.choices["roads"].epilog = ("curbside roads train SCANS... --out MODEL trains the learned per-point "
                                       "classifier (curbside roads train --help)")
    _add_common_to_commands(parser, [])
    return parser


def _add_common_to_commands(parser: argparse.ArgumentParser, path: list[str]) -> None:
    """Give every (nested) sub-command the common options, after its module has added its own (a
    command's own option of the same name wins), and record which command a namespace ran."""
    from .args import add_common_options

    if path:
        add_common_options(parser)
        parser.set_defaults(_cli_command=" ".join(path), _cli_parser=parser)  # the deepest command's wins
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            seen: set[int] = set()
            for name, child in action.choices.items():
                if id(child) not in seen:  # an alias names the same parser twice
                    seen.add(id(child))
                    _add_common_to_commands(child, path + [name])


_STOPPED_BY: list[int] = []  # the signal that stopped this run, once one has
_FINISHED: list[bool] = []  # set once the run has returned: a signal then has nothing to stop


def _on_signal(signum, frame):
    """SIGINT and SIGTERM stop the run the same way: an :class:`Interrupted` raised where the run is,
    so every temporary file is removed on the way out. Only the first signal raises: a second one
    must not cut the clean-up short."""
    if _STOPPED_BY or _FINISHED:
        return
    if _in_llvm(frame):
        # Inside numba's compiler the exception would be raised in a ctypes callback, where ctypes
        # prints it as "Exception ignored" and the run goes on: ask again in 50 ms, outside it.
        _ask_again(signum)
        return
    _STOPPED_BY.append(signum)
    raise Interrupted(signum)


def _ask_again(signum: int) -> None:
    """Deliver ``signum`` to the main thread again in 50 ms, so :func:`_on_signal` raises outside
    the callback it could not raise from."""
    import _thread
    import threading

    threading.Timer(0.05, _thread.interrupt_main, args=(signum,)).start()


def _in_llvm(frame) -> bool:
    while frame is not None:
        if "llvmlite" in frame.f_code.co_filename:
            return True
        frame = frame.f_back
    return False


_UNRAISABLE_BEFORE: list = []  # sys.unraisablehook as it was before the run


def _on_unraisable(unraisable) -> None:
    """An :class:`Interrupted` raised where Python cannot raise it (a weakref callback such as the
    import machinery's module locks) is only printed as "Exception ignored" and the run goes on: ask
    again in 50 ms, outside it, and print nothing. Anything else goes to the hook there was."""
    exc = unraisable.exc_value
    if isinstance(exc, Interrupted) and _STOPPED_BY and not _FINISHED:
        _STOPPED_BY.clear()
        _ask_again(exc.signum)
        return
    (_UNRAISABLE_BEFORE[0] if _UNRAISABLE_BEFORE else sys.__unraisablehook__)(unraisable)


def _install_signal_handlers() -> dict:
    """Route SIGINT and SIGTERM to :func:`_on_signal`; return the handlers they had."""
    import signal
    import threading

    _STOPPED_BY.clear()
    _FINISHED.clear()
    if threading.current_thread() is not threading.main_thread():
        return {}  # main() called from a thread (a test harness): signals stay as they are
    if sys.unraisablehook is not _on_unraisable:
        _UNRAISABLE_BEFORE[:] = [sys.unraisablehook]
        sys.unraisablehook = _on_unraisable
    return {signum: signal.signal(signum, _on_signal) for signum in (signal.SIGINT, signal.SIGTERM)}


def _restore_signal_handlers(previous: dict) -> None:
    import signal

    for signum, handler in previous.items():
        signal.signal(signum, handler)
    if previous and _UNRAISABLE_BEFORE:
        sys.unraisablehook = _UNRAISABLE_BEFORE.pop()


def _interrupted_exit(command: str) -> int:
    import signal

    signum = _STOPPED_BY[0] if _STOPPED_BY else signal.SIGINT
    print(f"curbside {command}: interrupted", file=sys.stderr)
    return 128 + int(signum)  # 130 for SIGINT (Ctrl-C), 143 for SIGTERM, as a shell reports them


def main(argv: list[str] | None = None, restore_signals: bool = True) -> int:
    """Run ``curbside ARGV``; return the exit code. ``restore_signals=False`` (the executable) keeps
    curbside's handlers after the run, so a signal while the interpreter shuts down does nothing."""
    previous = _install_signal_handlers()  # first: building the parser imports every command
    try:
        return _main(argv)
    except KeyboardInterrupt:  # stopped while the parser was built, before any command ran
        print("curbside: interrupted", file=sys.stderr)
        return 128 + int(_STOPPED_BY[0] if _STOPPED_BY else 2)
    except Exception:
        if not _STOPPED_BY:
            raise
        # The signal landed inside an import while the parser was built: a C extension's module
        # init (scipy's, numba's) turns the raised Interrupted into an ImportError.
        print("curbside: interrupted", file=sys.stderr)
        return 128 + int(_STOPPED_BY[0])
    finally:
        _FINISHED.append(True)
        if restore_signals:
            _restore_signal_handlers(previous)  # main() called in-process (tests) hands the signals back


def console_main() -> None:
    """The ``curbside`` executable. A Ctrl-C that lands after the run has returned (while Python shuts
    down) must not print Python's traceback over a run that finished whole: the handlers stay."""
    sys.exit(main(restore_signals=False))


# ``curbside roads train ...``: a sub-command under a command that takes positionals of its own
# (``roads IN OUT``), so argparse cannot nest it; main() picks it by its two tokens.
NESTED = {("roads", "train"): "curbside.cli.roads_train"}


def _nested_command(argv: list[str]):
    """``(parser, argv without the two command tokens)`` for a NESTED command, else None."""
    index, skip_value = 0, False
    for index, token in enumerate(argv):  # the first token that is not a top-level option
        if skip_value:
            skip_value = False
        elif token == "--config":
            skip_value = True
        elif not token.startswith("-"):
            break
    else:
        return None
    module_name = NESTED.get(tuple(argv[index:index + 2]))
    if module_name is None:
        return None
    from .args import add_common_options

    module = importlib.import_module(module_name)
    command = " ".join(argv[index:index + 2])
    parser = _Parser(prog=f"curbside {command}", description=(module.__doc__ or "").strip().split("\n\n")[0])
    module.add_train_arguments(parser)
    add_common_options(parser)
    parser.set_defaults(run=lambda args: module.run_train(args, argv[index]), command=argv[index],
                        _cli_command=command, _cli_parser=parser)
    return parser, argv[:index] + argv[index + 2:]


def _main(argv: list[str] | None) -> int:
    from .args import merge_common

    given = list(sys.argv[1:] if argv is None else argv)
    nested = _nested_command(given)
    parser, parse_argv = nested if nested else (build_parser(), given)
    try:
        args = parser.parse_args(parse_argv)
        merge_common(args)
        if args.config_file and getattr(args, "_cli_parser", None) is not None:
            args = _with_config(parser, args, parse_argv)
    except SystemExit as exc:  # --help, --version, a usage error: argparse has printed its line
        return int(exc.code or 0)
    except CurbsideError as exc:  # a --config file that does not fit the command
        print(f"curbside: error: {exc}", file=sys.stderr)
        return 2
    _configure_logging(args)
    if not getattr(args, "run", None):
        parser.print_help()
        return 0
    from .. import provenance

    # The run's record (curbside's version, the command, its options) that writers put into the products
    provenance.begin(argv if argv is not None else sys.argv[1:], args)
    try:
        if args.json:
            return _run_json(args)
        return _run(args)[0]
    finally:
        provenance.end()


def _with_config(parser, args, argv):
    """Parse again with the --config file's values as the command's defaults (the command line wins)."""
    from .args import apply_config, load_config, merge_common

    apply_config(args._cli_parser, load_config(args.config_file), args.config_file)
    args = parser.parse_args(argv)
    merge_common(args)
    return args


def _configure_logging(args) -> None:
    level = logging.ERROR if args.quiet else logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # Progress lines of a run whose stderr is not a terminal (curbside.progress) show unless --quiet.
    logging.getLogger("curbside.progress").setLevel(logging.ERROR if args.quiet else min(level, logging.INFO))
    if args.verbose < 2:
        # laspy logs its own ERROR line before raising; curbside already reports the problem once
        logging.getLogger("laspy").setLevel(logging.CRITICAL)


def _run(args) -> tuple[int, str | None]:
    """Run the command, then its --report; return the exit code and the error line, if any."""
    code, error = _guarded(args.run, args)
    if code == 0 and args.report:
        code, error = _guarded(_build_report, args)
    return code, error


def _run_json(args) -> int:
    """--json: the command's own lines go to stderr; stdout gets one JSON object, whatever the
    command (its summary where it passes one to ``emit_summary``, else what main() knows)."""
    import contextlib
    import json

    from .args import json_default, summary_of, written_outputs

    stdout = sys.stdout
    lines = _Tee(sys.stderr)
    with contextlib.redirect_stdout(lines):
        code, error = _run(args)
    result = {"command": getattr(args, "_cli_command", args.command), "exit_code": code}
    if error:
        result["error"] = error
    result["outputs"] = written_outputs(args) if code == 0 else []  # a failed run leaves none (atomic outputs)
    summary = summary_of(args)
    if not summary and lines.lines():
        summary = {"lines": lines.lines()}  # a command that passes no summary: what it printed
    result.update(summary)
    try:
        print(json.dumps(result, indent=2, default=json_default), file=stdout, flush=True)
    except BrokenPipeError:
        pass
    return code


class _Tee:
    """A text stream that writes through to ``target`` and keeps what was written."""

    def __init__(self, target):
        self.target, self.parts = target, []

    def write(self, text: str) -> int:
        """Write ``text`` through and keep it."""
        self.parts.append(text)
        return self.target.write(text)

    def flush(self) -> None:
        """Flush the target stream."""
        self.target.flush()

    def isatty(self) -> bool:
        """Never a terminal: progress goes to the log, not a bar."""
        return False

    def lines(self) -> list[str]:
        """The non-blank lines written so far."""
        return [line for line in "".join(self.parts).splitlines() if line.strip()]


def _build_report(args) -> int:
    """--report: the HTML report of the command's output, once the run has succeeded."""
    from ..errors import ParameterError
    from .args import emit_summary, written_outputs

    outputs = written_outputs(args)  # OUT, --out DIR, or the PREFIX.json of a --out PREFIX
    if not outputs:
        raise ParameterError(f"--report: curbside {args._cli_command} wrote no output to build a report of")
    try:
        from ..report import build_report
    except ImportError:
        raise ParameterError(f"--report: this curbside has no report builder yet (curbside.report.build_report); "
                             f"{outputs[0]} was written, leave out --report") from None
    page = build_report(outputs[0])
    emit_summary(args, {"report_html": str(page)}, f"report: {page}")
    return 0


def _guarded(func, args) -> tuple[int, str | None]:
    """Run ``func(args)``; a CurbsideError is one line on stderr and exit 2, an interrupt 128 + signal."""
    command = getattr(args, "_cli_command", args.command)
    try:
        return int(func(args) or 0), None
    except CurbsideError as exc:
        if _STOPPED_BY:  # a library that wrapped the interrupt in its own error (lazrs) still says "interrupted"
            return _interrupted_exit(command), "interrupted"
        print(f"curbside {command}: error: {exc}", file=sys.stderr)
        return 2, str(exc)
    except KeyboardInterrupt:
        return _interrupted_exit(command), "interrupted"
    except BrokenPipeError:
        return 0, None
    except Exception:
        if _STOPPED_BY:  # lazrs turns the interrupt raised inside its write callback into a LazrsError
            return _interrupted_exit(command), "interrupted"
        raise


if __name__ == "__main__":  # pragma: no cover
    console_main()
