"""Quiet output: no pybullet chatter at env creation, progress bars of a few lines outside a terminal."""

from __future__ import annotations

import ctypes
import io

from mobimanip.sim.client import SimClient
from mobimanip.training.progress import LOG_INTERVAL_S, progress_bar


def test_connecting_prints_nothing_on_stdout(capfd) -> None:
    for _ in range(2):
        SimClient().close()
    ctypes.CDLL(None).fflush(None)  # what pybullet's C code buffered reaches the captured descriptor now
    assert "argv[0]" not in capfd.readouterr().out


def test_stdout_still_works_after_a_connect(capfd) -> None:
    SimClient().close()
    print("still here", flush=True)
    assert capfd.readouterr().out.endswith("still here\n")


def test_a_bar_outside_a_terminal_writes_its_first_and_last_line_only() -> None:
    log = io.StringIO()
    bar = progress_bar(total=500, desc="work", file=log, mininterval=0.0)
    for i in range(500):
        bar.update(1)
        bar.set_postfix(i=i, refresh=False)
    bar.close()
    renders = [r for r in log.getvalue().replace("\r", "\n").splitlines() if r.startswith("work")]
    assert len(renders) <= 3 and "500/500" in renders[-1]
    assert bar.mininterval >= LOG_INTERVAL_S
