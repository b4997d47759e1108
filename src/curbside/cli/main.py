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
            "detect", "track", "monitor", "evaluate", "demo"]


class _Parser(argparse.ArgumentParser):
    """A usage error is one line that names the problem and where the options are listed, not the
    usage block (which runs to forty lines for ``simulate``); exit code 2 as argparse's own."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="curbside", description="Street LiDAR to maps people use.")
    parser.add_argument("--version", action="version", version=f"curbside {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"curbside.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"curbside.cli.{name}":
                continue  # a workflow that has not landed yet
            raise
        module.add_parser(sub)
    return parser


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
        import _thread
        import threading

        threading.Timer(0.05, _thread.interrupt_main, args=(signum,)).start()
        return
    _STOPPED_BY.append(signum)
    raise Interrupted(signum)


def _in_llvm(frame) -> bool:
    while frame is not None:
        if "llvmlite" in frame.f_code.co_filename:
            return True
        frame = frame.f_back
    return False


def _install_signal_handlers() -> dict:
    """Route SIGINT and SIGTERM to :func:`_on_signal`; return the handlers they had."""
    import signal
    import threading

    _STOPPED_BY.clear()
    _FINISHED.clear()
    if threading.current_thread() is not threading.main_thread():
        return {}  # main() called from a thread (a test harness): signals stay as they are
    return {signum: signal.signal(signum, _on_signal) for signum in (signal.SIGINT, signal.SIGTERM)}


def _restore_signal_handlers(previous: dict) -> None:
    import signal

    for signum, handler in previous.items():
        signal.signal(signum, handler)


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
    finally:
        _FINISHED.append(True)
        if restore_signals:
            _restore_signal_handlers(previous)  # main() called in-process (tests) hands the signals back


def console_main() -> None:
    """The ``curbside`` executable. A Ctrl-C that lands after the run has returned (while Python shuts
    down) must not print Python's traceback over a run that finished whole: the handlers stay."""
    sys.exit(main(restore_signals=False))


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, a usage error: argparse has printed its line
        return int(exc.code or 0)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2), format="%(levelname)s %(name)s: %(message)s"
    )
    if args.verbose < 2:
        # laspy logs its own ERROR line before raising; curbside already reports the problem once
        logging.getLogger("laspy").setLevel(logging.CRITICAL)
    if not getattr(args, "run", None):
        parser.print_help()
        return 0
    return _run(args)


def _run(args) -> int:
    try:
        return int(args.run(args) or 0)
    except CurbsideError as exc:
        if _STOPPED_BY:  # a library that wrapped the interrupt in its own error (lazrs) still says "interrupted"
            return _interrupted_exit(args.command)
        print(f"curbside {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted_exit(args.command)
    except BrokenPipeError:
        return 0
    except Exception:
        if _STOPPED_BY:  # lazrs turns the interrupt raised inside its write callback into a LazrsError
            return _interrupted_exit(args.command)
        raise


if __name__ == "__main__":  # pragma: no cover
    console_main()
