"""The long fuzz run of the ``sapgo`` command line.

    python bench/fuzz.py --minutes 30 --out DIR [--workers 2] [--seed 0] [--timeout 20]

Cases are made by ``tests/fuzz_harness.py`` (every command's example
project with one to three mutations; see there) and run in worker processes,
each calling ``sapgo.cli.main`` in-process under a SIGALRM time bound (a
case over ``--timeout`` seconds is a HANG; a worker stuck past the bound in C
code is killed and the case is a HANG too) and an address-space limit
(``--memory-gb``, so that an absurd allocation is a MemoryError, not the
machine's end).

Written under DIR:

``summary.txt`` / ``summary.json``
    counts per command × outcome and per seed; the distinct failures
    (signature = outcome + exception type + innermost sapgo frame, or the
    normalised message), each with its count and a minimal reproducer.
``failures/OUTCOME/SIGNATURE/CASE/``
    every failing case (up to ``--save-per-signature``): ``in/`` (the
    input files), ``argv.json``, ``repro.sh``, ``stderr.txt``,
    ``stdout.txt``, ``traceback.txt``, ``result.json`` (mutations included).
``minimal/SIGNATURE/``
    the reproducer of each distinct failure with mutations dropped while the
    signature stayed the same.
``notes/``
    one example of each non-failing but noted signature (``MSG_NO_FILE``,
    ``OK_WARNING``).
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import json
import multiprocessing as mp
import os
import random
import re
import sys
import tempfile
import time
from multiprocessing.connection import wait
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import fuzz_harness as H  # noqa: E402


# ---------------------------------------------------------------------------
# workers

def _worker(conn, timeout: float, memory_limit: int | None, dump_path: str) -> None:
    import warnings
    warnings.simplefilter("ignore")
    seeds = {s.name: s for s in H.all_seeds(shared=True)}
    dump = open(dump_path, "w")
    while True:
        msg = conn.recv()
        if msg is None:
            break
        case_id, seed_name, files, argv, muts = msg
        seed = seeds[seed_name]
        case = H.Case(seed, H.State(files, argv), [H.mutation_from_json(m) for m in muts])
        try:
            dump.seek(0)
            dump.truncate()
            # SIGALRM cannot interrupt a loop in C (LAPACK): the watchdog writes the Python stack
            # for the parent, which kills the worker.
            res = H.run_case(case, timeout=timeout, memory_limit=memory_limit, watchdog=(timeout + 5, dump, False))
        except BaseException as exc:  # noqa: BLE001 - the harness itself failed; say so
            import traceback
            res = H.Result(seed_name, H.TRACEBACK, [f"harness: {exc!r}"], None, "", "", argv, 0.0,
                           f"{H.TRACEBACK} | harness | {type(exc).__name__}",
                           traceback=traceback.format_exc(), mutations=case.describe())
        conn.send((case_id, res))


class Pool:
    def __init__(self, n: int, timeout: float, memory_limit: int | None) -> None:
        self.ctx = mp.get_context("spawn")
        self.timeout = timeout
        self.hard = timeout + 15.0
        self.dump_dir = Path(tempfile.mkdtemp(prefix="sapgo-fuzz-dumps-"))
        self.n_started = 0
        self.memory_limit = memory_limit
        self.slots = [self._start() for _ in range(n)]

    def _start(self) -> dict:
        parent, child = self.ctx.Pipe()
        self.n_started += 1
        dump = str(self.dump_dir / f"worker{self.n_started}.txt")
        p = self.ctx.Process(target=_worker, args=(child, self.timeout, self.memory_limit, dump), daemon=True)
        p.start()
        child.close()
        return {"proc": p, "conn": parent, "task": None, "t0": 0.0, "dump": dump}

    def idle(self) -> list[dict]:
        return [s for s in self.slots if s["task"] is None]

    def submit(self, slot: dict, case_id: int, case: H.Case) -> None:
        slot["task"] = (case_id, case)
        slot["t0"] = time.monotonic()
        slot["conn"].send((case_id, case.seed.name, case.state.files, case.state.argv,
                           [m.as_json() for m in case.mutations]))

    def collect(self, wait_s: float = 0.5) -> list[tuple[H.Case, H.Result]]:
        busy = [s for s in self.slots if s["task"] is not None]
        out = []
        if not busy:
            return out
        ready = wait([s["conn"] for s in busy], timeout=wait_s)
        for s in busy:
            if s["conn"] in ready:
                try:
                    case_id, res = s["conn"].recv()
                except (EOFError, OSError):
                    out.append((s["task"][1], self._dead(s, "the worker died (crash/abort)")))
                    continue
                out.append((s["task"][1], res))
                s["task"] = None
            elif time.monotonic() - s["t0"] > self.hard:
                out.append((s["task"][1], self._dead(s, f"worker stuck over {self.hard:.0f} s; killed")))
        return out

    def _dead(self, slot: dict, why: str) -> H.Result:
        case = slot["task"][1]
        code = slot["proc"].exitcode
        slot["proc"].kill()
        slot["proc"].join(5)
        outcome = H.HANG if "stuck" in why else H.TRACEBACK
        stack = ""
        try:
            stack = Path(slot["dump"]).read_text(errors="replace")
        except OSError:
            pass
        where = None
        for m in re.finditer(r'File "([^"]+)", line (\d+) in (\S+)', stack):
            if "/sapgo/" in m.group(1) and "/tests/" not in m.group(1):
                fn = m.group(1)
                where = f"{fn[fn.rindex('/sapgo/') + 1:]}:{m.group(2)} in {m.group(3)}"
                break
        if outcome == H.HANG:
            sig = f"{outcome} | {case.seed.name} | stuck in C code (SIGALRM did not interrupt) under {where or '?'}"
        else:
            sig = f"{outcome} | {case.seed.name} | {why}"
        res = H.Result(case.seed.name, outcome, [f"{outcome}: {why} (exit code {code})"], code, "", "",
                       case.state.argv, self.hard, sig, exc_where=where, traceback=stack or None,
                       mutations=case.describe())
        slot.update(self._start())
        return res

    def run_one(self, case: H.Case) -> H.Result:
        slot = self.slots[0]
        self.submit(slot, -1, case)
        while True:
            for c, r in self.collect(1.0):
                if c is case:
                    return r

    def close(self) -> None:
        for s in self.slots:
            try:
                if s["task"] is None:
                    s["conn"].send(None)
            except OSError:
                pass
        for s in self.slots:
            s["proc"].join(2)
            if s["proc"].is_alive():
                s["proc"].kill()


# ---------------------------------------------------------------------------

def _slug(sig: str) -> str:
    h = hashlib.sha1(sig.encode()).hexdigest()[:8]
    words = re.sub(r"[^A-Za-z0-9_.-]+", "_", sig)[:70].strip("_")
    return f"{words}-{h}"


def table(counts: dict[str, collections.Counter], rows: list[str]) -> str:
    cols = [o for o in H.OUTCOMES if any(counts[r][o] for r in rows)]
    w = max([len(r) for r in rows] + [8])
    lines = [f"{'':<{w}} " + " ".join(f"{c:>14}" for c in cols) + f" {'total':>7}"]
    for r in rows:
        lines.append(f"{r:<{w}} " + " ".join(f"{counts[r][c]:>14}" for c in cols) + f" {sum(counts[r].values()):>7}")
    tot = collections.Counter()
    for r in rows:
        tot.update(counts[r])
    lines.append(f"{'total':<{w}} " + " ".join(f"{tot[c]:>14}" for c in cols) + f" {sum(tot.values()):>7}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--out", required=True, help="directory for the summary and the failing cases")
    ap.add_argument("--workers", type=int, default=max(1, min(2, os.cpu_count() or 1)))
    ap.add_argument("--seed", type=int, default=0, help="random seed of the case generator")
    ap.add_argument("--timeout", type=float, default=20.0, help="per-case time bound [s] (HANG beyond)")
    ap.add_argument("--memory-gb", type=float, default=6.0, help="address-space limit per worker (0: none)")
    ap.add_argument("--only", help="regular expression on seed names")
    ap.add_argument("--no-shared", action="store_true", help="no seeds from ../shared/data")
    ap.add_argument("--sweep", action="store_true", help="first run every systematic single mutation "
                    "(each TOML leaf, CSV column and option value; fuzz_harness.sweep_cases), then random cases")
    ap.add_argument("--save-per-signature", type=int, default=200, help="failing cases saved per signature "
                    "(0: all)")
    args = ap.parse_args(argv)

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [s for s in H.all_seeds(shared=not args.no_shared) if not args.only or re.search(args.only, s.name)]
    by_cmd: dict[str, list[H.Seed]] = collections.defaultdict(list)
    for s in seeds:
        by_cmd[s.command].append(s)
    commands = sorted(by_cmd)
    rng = random.Random(args.seed)
    budget = args.minutes * 60.0
    t_start = time.monotonic()
    reserve = min(0.1 * budget, 90.0)          # for minimizing at the end
    memory = int(args.memory_gb * 1024 ** 3) if args.memory_gb > 0 else None
    pool = Pool(args.workers, args.timeout, memory)

    per_cmd: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    per_seed: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    sigs: dict[str, dict] = {}
    saved: collections.Counter = collections.Counter()
    n_done = 0
    case_id = 0
    last_print = t_start
    seeds_by_name = {s.name: s for s in seeds}

    def record(case: H.Case, res: H.Result) -> None:
        nonlocal n_done
        n_done += 1
        cmd = case.seed.command
        per_cmd[cmd][res.outcome] += 1
        per_seed[case.seed.name][res.outcome] += 1
        if res.outcome in H.FAILURES or res.outcome in (H.MSG_NO_FILE, H.OK_WARNING):
            e = sigs.setdefault(res.signature, {"count": 0, "outcome": res.outcome, "seeds": collections.Counter(),
                                                "best": None, "example": None})
            e["count"] += 1
            e["seeds"][case.seed.name] += 1
            if e["best"] is None or (len(case.mutations), sum(map(len, case.state.files.values()))) < (
                    len(e["best"][0].mutations), sum(map(len, e["best"][0].state.files.values()))):
                e["best"] = (case, res)
            if res.outcome in H.FAILURES:
                cap = args.save_per_signature
                if cap == 0 or saved[res.signature] < cap:
                    saved[res.signature] += 1
                    H.save_case(case, res, out / "failures" / res.outcome / _slug(res.signature)
                                / f"case{case_id:07d}")

    sweep = iter(c for s in seeds for c in H.sweep_cases(s)) if args.sweep else iter(())

    def next_case() -> H.Case:
        for c in sweep:
            return c
        cmd = rng.choice(commands)
        seed = rng.choice(by_cmd[cmd])
        return H.make_case(seed, H.RandomChooser(rng))

    try:
        while time.monotonic() - t_start < budget - reserve:
            for slot in pool.idle():
                case = next_case()
                case_id += 1
                pool.submit(slot, case_id, case)
            for case, res in pool.collect(0.5):
                record(case, res)
            if time.monotonic() - last_print > 30:
                last_print = time.monotonic()
                fails = sum(e["count"] for e in sigs.values() if e["outcome"] in H.FAILURES)
                print(f"[{(last_print - t_start) / 60:5.1f} min] {n_done} cases, {fails} failing, "
                      f"{sum(1 for e in sigs.values() if e['outcome'] in H.FAILURES)} distinct", flush=True)
        # drain
        t_drain = time.monotonic()
        while any(s["task"] is not None for s in pool.slots) and time.monotonic() - t_drain < pool.hard + 5:
            for case, res in pool.collect(0.5):
                record(case, res)
        # minimize
        minimal: dict[str, tuple[H.Case, H.Result]] = {}
        for sig, e in sorted(sigs.items(), key=lambda kv: -kv[1]["count"]):
            case, res = e["best"]
            if e["outcome"] in H.FAILURES and len(case.mutations) > 1 and time.monotonic() - t_start < budget:
                case, res = H.minimize(case, res, pool.run_one, budget=8)
            minimal[sig] = (case, res)
            sub = "minimal" if e["outcome"] in H.FAILURES else "notes"
            H.save_case(case, res, out / sub / _slug(sig))
    finally:
        pool.close()

    elapsed = time.monotonic() - t_start
    lines = [f"sapgo fuzz: {n_done} cases in {elapsed / 60:.1f} min, {args.workers} workers, seed {args.seed}, "
             f"timeout {args.timeout:g} s", "", "COUNTS PER COMMAND × OUTCOME", table(per_cmd, commands), "",
             "COUNTS PER SEED", table(per_seed, sorted(per_seed)), ""]
    for title, wanted in (("DISTINCT FAILURES", H.FAILURES), ("NOTED (not failures yet)", (H.MSG_NO_FILE, H.OK_WARNING))):
        lines.append(title)
        items = [(s, e) for s, e in sigs.items() if e["outcome"] in wanted]
        items.sort(key=lambda kv: (H.OUTCOMES.index(kv[1]["outcome"]), -kv[1]["count"]))
        for k, (sig, e) in enumerate(items, 1):
            case, res = minimal.get(sig, e["best"])
            lines.append(f"{k:3d}. [{e['count']}×] {sig}")
            lines.append(f"     seeds: {', '.join(f'{n} ({c})' for n, c in e['seeds'].most_common(4))}")
            lines.append(f"     reproducer: {case.describe()}")
            lines.append(f"     argv: sapgo {' '.join(case.state.argv)}")
            if res.exc_type:
                lines.append(f"     exception: {res.exc_type}: {(res.exc_message or '')[:200]!r}")
            if res.stderr.strip():
                lines.append(f"     stderr: {res.stderr.strip()[:300]!r}")
            lines.append(f"     saved: {('minimal' if e['outcome'] in H.FAILURES else 'notes')}/{_slug(sig)}")
        lines.append("")
    if H.HARNESS_ERRORS:
        lines += ["HARNESS ERRORS (mutations that raised; skipped)"] + [f"  {n}× {k}" for k, n in
                                                                       H.HARNESS_ERRORS.most_common()] + [""]
    text = "\n".join(lines)
    (out / "summary.txt").write_text(text + "\n")
    (out / "summary.json").write_text(json.dumps({
        "cases": n_done, "seconds": elapsed, "workers": args.workers, "seed": args.seed,
        "per_command": {k: dict(v) for k, v in per_cmd.items()},
        "per_seed": {k: dict(v) for k, v in per_seed.items()},
        "signatures": {s: {"count": e["count"], "outcome": e["outcome"], "seeds": dict(e["seeds"]),
                           "reproducer": minimal.get(s, e["best"])[0].describe(),
                           "mutations": [m.as_json() for m in minimal.get(s, e["best"])[0].mutations],
                           "dir": _slug(s)} for s, e in sigs.items()}}, indent=1) + "\n")
    print(text)
    return 1 if any(e["outcome"] in H.FAILURES for e in sigs.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
