"""Reading a runs.csv written by tools/few_shot, for the scripts that tabulate it."""
import csv
import sys


def load_runs(path, need, who):
    """The rows of `path` as dicts; exits naming `who`, the file and the columns `need` when it
    cannot be read or lacks them."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        sys.exit(f"{who}: {path}: {e.strerror}")
    if not rows or not set(need) <= set(rows[0]):
        sys.exit(f"{who}: {path}: not a few_shot runs.csv (needs columns {sorted(need)})")
    return rows
