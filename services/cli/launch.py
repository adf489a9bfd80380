"""The `railsweep` console script's entry: the CLI imported with the garbage collector paused.

Importing numpy, numba, pydantic, zenoh and the project makes hundreds of thousands of objects
that live as long as the process; the collector's passes over them while they are being made cost
a run about a tenth of its start (measured: 1.92 -> 1.67 s CPU, median of five one-frequency
runs). After the imports they are frozen (never scanned again) and collection is back on, so a
long run's memory is managed as usual.
"""

from __future__ import annotations

import gc


def main() -> int:
    """Entry point of `railsweep` and `python -m services.cli`; returns the exit code."""
    gc.disable()
    try:
        from services.cli.main import main as cli_main
    finally:
        gc.freeze()
        gc.enable()
    return cli_main(fresh_process=True)
