"""Text progress bars for dse.train_policy and dse.search_weights callbacks."""

import sys
import time
from typing import Callable, Optional, TextIO

from ._dse import TrainingProgress


def _duration(seconds: float) -> str:
    if not seconds >= 0 or seconds == float("inf"):
        return "?"
    whole = int(seconds)
    if whole >= 3600:
        return f"{whole // 3600}h{whole // 60 % 60:02d}m"
    if whole >= 60:
        return f"{whole // 60}m{whole % 60:02d}s"
    return f"{seconds:.1f}s"


def progress_bar(width: int = 30, stream: Optional[TextIO] = None) -> Callable[[TrainingProgress], None]:
    """A train_policy progress callback drawing one line, redrawn in place on a terminal:

        [#########.....................]  3000/10000  loss 0.0412  412 steps/s  ETA 17.0s

    Off a terminal (a log file, CI) it writes a line at each tenth of the run instead of redrawing.
    """
    out = stream if stream is not None else sys.stderr
    redraw = hasattr(out, "isatty") and out.isatty()
    started = time.monotonic()
    last_tenth = [-1]

    def report(p: TrainingProgress) -> None:
        done = p.step / p.total_steps if p.total_steps > 0 else 1.0
        filled = int(round(width * min(done, 1.0)))
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {p.step:>6}/{p.total_steps}  loss {p.smoothed_loss:.4f}  "
                f"{p.steps_per_second:.0f} steps/s  ETA {_duration(p.eta_seconds)}")
        finished = p.step >= p.total_steps
        tenth = int(10 * min(done, 1.0))
        if not redraw and tenth == last_tenth[0] and not finished:
            return
        last_tenth[0] = tenth
        if redraw:
            out.write("\r" + line + ("\n" if finished else ""))
        else:
            out.write(line + "\n")
        if finished and not redraw:
            out.write(f"trained in {_duration(time.monotonic() - started)}\n")
        out.flush()

    return report
