"""The executable keeps curbside's signal handlers after a run: a Ctrl-C that lands while Python shuts
down (the run already whole on disk) prints no traceback and does not turn the exit into a crash."""
import os
import signal

import pytest

from curbside.cli import main as cli_main


def test_a_signal_after_the_run_has_returned_does_nothing():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        code = cli_main.main(["--version"], restore_signals=False)
        assert code == 0
        assert signal.getsignal(signal.SIGINT) is cli_main._on_signal
        os.kill(os.getpid(), signal.SIGINT)  # would raise Interrupted (or KeyboardInterrupt) if it stopped anything
        os.kill(os.getpid(), signal.SIGTERM)
    finally:
        signal.signal(signal.SIGINT, before[0])
        signal.signal(signal.SIGTERM, before[1])


def test_in_process_calls_hand_the_signals_back():
    before = signal.getsignal(signal.SIGINT)
    assert cli_main.main(["--version"]) == 0
    assert signal.getsignal(signal.SIGINT) is before


def test_a_signal_inside_an_import_while_the_parser_is_built_is_an_interrupt(monkeypatch, capsys):
    """A Ctrl-C landing inside a C extension's module init (scipy's) comes out as an ImportError: it is
    still 'interrupted' with exit 130 and no traceback (seen in a fresh-clone CI run)."""
    import signal

    from curbside.cli import main as cli_main

    def build_parser_hit_by_sigint():
        cli_main._STOPPED_BY.append(signal.SIGINT)  # what _on_signal records before it raises
        raise ImportError("initialization failed")

    monkeypatch.setattr(cli_main, "build_parser", build_parser_hit_by_sigint)
    monkeypatch.setattr(cli_main, "_STOPPED_BY", [])
    monkeypatch.setattr(cli_main, "_FINISHED", [])
    assert cli_main.main(["info", "x.laz"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "curbside: interrupted" and "Traceback" not in err


def test_an_interrupt_raised_inside_a_weakref_callback_is_asked_again_outside_it(capsys):
    """A signal landing in a weakref callback (the import machinery's module locks) raises there, where
    Python only prints "Exception ignored" and goes on: the run is interrupted 50 ms later anyway, with
    no traceback printed."""
    import signal as signals
    import time
    import weakref

    from curbside.cli import main as cli_main
    from curbside.errors import Interrupted

    previous = cli_main._install_signal_handlers()
    if not previous:
        pytest.skip("not the main thread: main() leaves signals alone there")

    class Held:
        pass

    held = Held()
    ref = weakref.ref(held, lambda _: cli_main._on_signal(signals.SIGINT, None))
    try:
        with pytest.raises(Interrupted):
            del held  # the callback raises; Python reports it as unraisable
            time.sleep(2.0)  # the interrupt asked again lands here
    finally:
        cli_main._restore_signal_handlers(previous)
    assert ref() is None
    assert "Traceback" not in capsys.readouterr().err
