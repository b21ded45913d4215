"""Progress bars for every command: live on a terminal, a few lines in a log file.

tqdm redraws its bar with a carriage return; where the output is not a terminal (a log file, CI, a pipe)
every redraw becomes a line of the log. :func:`progress_bar` keeps tqdm's behaviour on a terminal and
otherwise redraws at most every :data:`LOG_INTERVAL_S`, so that a run leaves its first line, one line per
half minute and its last line. Callers update the postfix with ``set_postfix(..., refresh=False)`` so that
it shows at the next redraw instead of forcing one.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any, TextIO

from tqdm.auto import tqdm

#: Seconds between redraws when the output is not a terminal.
LOG_INTERVAL_S = 30.0


def is_terminal(stream: TextIO | None) -> bool:
    """Whether ``stream`` (default: stderr, where tqdm writes) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_bar(iterable: Iterable[Any] | None = None, **kwargs: Any) -> tqdm:
    """A tqdm bar (same arguments) that writes a few lines, not one per update, outside a terminal.

    Outside a terminal ``mininterval`` and ``maxinterval`` are raised to :data:`LOG_INTERVAL_S`.
    """
    if not kwargs.get("disable") and not is_terminal(kwargs.get("file")):
        kwargs["mininterval"] = max(float(kwargs.get("mininterval", 0.1)), LOG_INTERVAL_S)
        kwargs["maxinterval"] = max(float(kwargs.get("maxinterval", 10.0)), LOG_INTERVAL_S)
    return tqdm(iterable, **kwargs)


__all__ = ["LOG_INTERVAL_S", "is_terminal", "progress_bar"]
