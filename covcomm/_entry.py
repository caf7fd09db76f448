"""The ``covcomm`` console script: an interrupt during the first imports is still clean."""

from __future__ import annotations

import signal
import sys


def _terminate(signum: int, frame: object) -> None:  # noqa: ARG001
    raise KeyboardInterrupt


def main() -> int:
    """Import the command line and run it; Ctrl-C or SIGTERM while importing exits 130."""
    signal.signal(signal.SIGTERM, _terminate)
    try:
        from covcomm.cli import main as cli_main
    except KeyboardInterrupt:
        print("interrupted (nothing written)", file=sys.stderr)
        return 130
    try:
        return cli_main()
    except KeyboardInterrupt:  # past the command line's own handling, on the way out
        from covcomm.cli import exit_interrupted

        return exit_interrupted()
    finally:  # the outputs are settled: the last instructions are not interrupted
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
