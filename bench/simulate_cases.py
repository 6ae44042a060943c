"""Monte Carlo throughput of sapgo.simulate.run_study: cases per second of the
Apollo 15 strip (11 photos, all controls: tracking at σ_V 0.5 m/s, altimeter,
stellar camera; photo 1 fixed), serially, on a local process pool and,
optionally, on a Dask LocalCluster, with a check that every executor gives
the same numbers bit for bit.

    .venv/bin/pip install -e '.[dask]'          # distributed only for --dask
    .venv/bin/python bench/simulate_cases.py [--cases 200] [--workers 2] [--dask] [--repeat 3] [--seed 0]

Printed per executor: cases, wall time of run_study [s] (median of
``--repeat`` interleaved runs), cases per second and the speed-up over the
serial run. The process pool's time includes starting its (spawned) workers,
as each call of run_study pays it; the Dask cluster is started before the
clock runs (a cluster outlives one study; it is started anew for each repeat
so that its idle workers do not share the CPUs with the other runs) and its
start-up is printed apart. The truth of the strip is computed once before
timing. Exit status 1 if any run's cases differ from the first serial run's.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from sapgo.simulate import Case, StudyResult, apollo15_study, run_case, run_study  # noqa: E402


def identical(a: StudyResult, b: StudyResult) -> str | None:
    """None if every case of ``b`` equals that of ``a`` bit for bit (and in
    order), else where the first difference is."""
    if [c.case for c in b.cases] != [c.case for c in a.cases]:
        return "cases out of order"
    for x, y in zip(a.cases, b.cases):
        for f in dataclasses.fields(Case):
            u, v = getattr(x, f.name), getattr(y, f.name)
            if isinstance(u, np.ndarray):
                same = u.dtype == v.dtype and u.shape == v.shape and u.tobytes() == v.tobytes()
            elif isinstance(u, float):
                same = np.float64(u).tobytes() == np.float64(v).tobytes()
            else:
                same = u == v
            if not same:
                return f"case {x.case}, {f.name}"
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=200, help="cases of the study (default 200)")
    ap.add_argument("--workers", type=int, default=2, help="process-pool and Dask workers (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dask", action="store_true", help="also on a Dask LocalCluster (needs 'distributed')")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved runs per executor; the median is printed")
    args = ap.parse_args(argv)
    if args.cases < 1 or args.workers < 1 or args.repeat < 1:
        ap.error("--cases, --workers and --repeat must be at least 1")

    study = apollo15_study("all", 0.5, cases=args.cases, seed=args.seed)
    run_case(study, 0)  # the truth, cached in this process; imports warm
    print(f"{study.name}: {args.cases} cases, seed {args.seed}; {os.cpu_count()} CPUs, "
          f"Python {sys.version.split()[0]}, NumPy {np.__version__}")

    if args.dask:
        try:
            from distributed import LocalCluster
        except ImportError:
            print("--dask: the 'distributed' package is not installed (pip install 'sapgo[dask]')", file=sys.stderr)
            return 2
    names = ["serial", f"process pool, {args.workers} workers"] + (
        [f"Dask LocalCluster, {args.workers} workers"] if args.dask else [])
    seconds: dict[str, list[float]] = {n: [] for n in names}
    startup: list[float] = []
    reference: StudyResult | None = None
    status = 0

    def record(name: str, res: StudyResult) -> None:
        nonlocal reference, status
        seconds[name].append(res.seconds)
        reference = reference or res
        diff = identical(reference, res)
        if diff:
            print(f"DIFFERENT from serial: {name} ({diff})")
            status = 1

    for _ in range(args.repeat):
        record(names[0], run_study(study, workers=1, progress=False))
        record(names[1], run_study(study, workers=args.workers, progress=False))
        if args.dask:
            t0 = time.perf_counter()
            with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                startup.append(time.perf_counter() - t0)
                record(names[2], run_study(study, scheduler=cluster.scheduler_address, progress=False))
    if startup:
        print(f"(Dask LocalCluster start-up {statistics.median(startup):.2f} s median, not counted)")

    wall = {n: statistics.median(v) for n, v in seconds.items()}
    width = max(map(len, names))
    print(f"\n{'executor':<{width}}  {'cases':>6}  {'wall s':>7}  {'cases/s':>8}  {'speed-up':>8}")
    for n in names:
        print(f"{n:<{width}}  {args.cases:>6}  {wall[n]:>7.2f}  {args.cases / wall[n]:>8.1f}  "
              f"{wall[names[0]] / wall[n]:>7.2f}×")
    print("  (all runs [s]: " + "; ".join(f"{n}: " + ", ".join(f"{t:.2f}" for t in seconds[n]) for n in names) + ")")
    if not status:
        print(f"\nidentical bit for bit across executors and repeats: {', '.join(names)} "
              f"({reference.n_converged}/{args.cases} converged)")
    return status


if __name__ == "__main__":
    sys.exit(main())
