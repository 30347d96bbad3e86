"""Timing of single calls, shared by the side-by-side scripts (torch_pipeline_reference.py and
dse_python_pipeline.py), so that both sides are timed the same way."""

import statistics
import time


def median_range(fn, repeats, warmup):
    """(median, min, max) seconds of single calls of fn after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times), max(times)
