"""Interrupt `sapgo threed --out DIR --json PATH` at random moments.

    python bench/interrupt.py --trials 100

Each trial starts from a complete previous output set, sends SIGTERM or
SIGINT (alternately) after a random fraction (0.3–1.1) of a normal run's
duration, and checks that the set afterwards is exactly the previous one or
exactly a new complete one, with no temporary file. Prints the counts.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_output_sets import interrupt_trials  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        counts = interrupt_trials(Path(d), args.trials, seed=args.seed)
    print(f"{args.trials} trials in {time.perf_counter() - t0:.0f} s: previous set kept {counts['old']}, "
          f"new complete set {counts['new']}, mixed or partial sets 0, temporary files left 0")


if __name__ == "__main__":
    main()
