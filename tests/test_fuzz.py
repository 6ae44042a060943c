"""A short fuzz run of every command (the long run: ``bench/fuzz.py``).

Each command's example project (``examples/``; the AICON block is
synthesised) is mutated by ``tests/fuzz_harness.py`` — bytes, lines, CSV
columns and cells, TOML values, Krumm and AICON tokens, option values,
coordinate offsets — and run in-process through ``sapgo.cli.main``. The run
is deterministic (Hypothesis, ``derandomize=True``) and bounded: a few
seconds per seed, well under a minute in all.

Refused: a traceback (an exception escaping ``main`` or an exit status other
than 0 and 2), a hang (over the per-case bound), an input file changed, a
partial or misplaced output set, an error message of other than one
``sapgo: error:`` line, and non-finite results without a "not reliable"
verdict. Counted but not refused yet: one-line errors that name no file
after a file was mutated (``MSG_NO_FILE``) and successful runs that let a
Python warning reach standard error (``OK_WARNING``).
"""

from __future__ import annotations

import collections
import sys
import time

import pytest

pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, Phase, given, settings, strategies as st  # noqa: E402

import fuzz_harness as H  # noqa: E402

#: Examples per seed (by command; about 3 s each here), and a wall-clock safety bound per seed
#: (cases beyond it are not run: it only bites on a slow machine or when cases hang).
EXAMPLES = {"adjust": 15, "aicon": 40, "calibrate": 40, "slope": 30, "threed": 50, "threed-simulate": 50,
            "simulate": 25}
DEFAULT_EXAMPLES = 80
SEED_BUDGET_S = 8.0
#: Per-case bound: a case over it is a HANG.
CASE_TIMEOUT_S = 10.0

SEEDS = H.all_seeds(shared=False)


def _memory_limit(extra_gb: float = 4.0) -> int | None:
    """This process's address space now plus ``extra_gb`` (None where unknown)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024 + int(extra_gb * 1024 ** 3)
    except OSError:
        pass
    return None


def _run_seed(seed: H.Seed, examples: int, budget_s: float) -> tuple[list[H.Result], collections.Counter]:
    results: list[H.Result] = []
    counts: collections.Counter = collections.Counter()
    limit = _memory_limit()
    t0 = time.monotonic()

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              phases=(Phase.explicit, Phase.generate), suppress_health_check=list(HealthCheck))
    @given(st.data())
    def one(data):
        case = H.make_case(seed, H.HypothesisChooser(data))
        if time.monotonic() - t0 > budget_s:
            return
        # The watchdog ends the session (with the Python stack on stderr) should a case loop inside
        # C code, where SIGALRM cannot interrupt it: a hang of the suite is worse.
        res = H.run_case(case, timeout=CASE_TIMEOUT_S, memory_limit=limit,
                         watchdog=(6 * CASE_TIMEOUT_S, sys.__stderr__, True))
        counts[res.outcome] += 1
        if res.failed:
            results.append(res)

    one()
    return results, counts


def _explain(seed: H.Seed, failures: list[H.Result], counts: collections.Counter) -> str:
    by_sig: dict[str, list[H.Result]] = collections.defaultdict(list)
    for r in failures:
        by_sig[r.signature].append(r)
    out = [f"{seed.name}: {dict(counts)}"]
    for sig, rs in by_sig.items():
        r = min(rs, key=lambda x: len(x.mutations))
        out.append(f"  [{len(rs)}×] {sig}\n      mutations: {r.mutations}\n      stderr: {r.stderr.strip()[:240]!r}")
    return "\n".join(out)


@pytest.mark.parametrize("seed", SEEDS, ids=[s.name for s in SEEDS])
def test_fuzz_command(seed):
    failures, counts = _run_seed(seed, EXAMPLES.get(seed.command, DEFAULT_EXAMPLES), SEED_BUDGET_S)
    assert sum(counts.values()) > 0
    assert not failures, _explain(seed, failures, counts)


def test_unmutated_seeds_succeed():
    """The seeds themselves run to a clean exit 0 (else the fuzzing starts from a broken project)."""
    bad = []
    for seed in SEEDS:
        res = H.run_case(H.Case(seed, seed.state(), []), timeout=60)
        if res.outcome != H.OK:
            bad.append(f"{seed.name}: {res.problems} {res.stderr.strip()[:200]}")
    assert not bad, "\n".join(bad)


def test_mutations_replay_deterministically():
    """A case's mutations, replayed on the seed, give the same files and argv (for reproducers)."""
    import random
    rng = random.Random(5)
    for seed in SEEDS:
        for _ in range(5):
            case = H.make_case(seed, H.RandomChooser(rng))
            again = H.replay(seed, case.mutations)
            assert again.state.files == case.state.files and again.state.argv == case.state.argv, case.describe()


#: Reproducers found by bench/fuzz.py (seed, mutations), kept as regression cases.
KNOWN = [
    # ValueError 'embedded null byte' from os.open in sapgo/io/files.py read_input: a NUL in a table's file name
    ("adjust:block", [H.Mutation("toml_set", "project.toml", (("image_coordinates", "file"), "\x00.csv", "file"))]),
    ("threed:18-23", [H.Mutation("toml_set", "model_18-23.toml", (("ground", "file"), "\x00.csv", "file"))]),
    # ValueError in sapgo/io/report.py to_json (NaN not JSON compliant): a THREED model table cut to 16 lines
    ("slope:threed-chain", [H.Mutation("lines_keep", "model_22-27.csv", (16,))]),
    # OverflowError in sapgo/simulate/_tracking.py _axis (sigma_v ** 2)
    ("simulate:apollo15", [H.Mutation("option", None, ("--sigma-v", ("1e300",), False))]),
    # TypeError (unhashable list) in sapgo/io/calibration_project.py _read_units
    ("calibrate:rbv", [H.Mutation("toml_set", "project.toml", (("units", "angles"), "[1,2,3,4]"))]),
    # HANG: LAPACK dgesdd looping on non-finite numbers (SIGALRM cannot interrupt it)
    ("threed-simulate:case1", [H.Mutation("option", None, ("--scale", ("1e300",), False))]),
    # impossible simulations: exit 2, one line, the complete report written
    ("calibrate:simulate", [H.Mutation("option", None, ("--max-iterations", ("2",), False))]),
    ("simulate:manifest", [H.Mutation("toml_delete", "apollo15_ground_control.toml", (("errors",),))]),
]


@pytest.mark.parametrize("name,mutations", KNOWN, ids=[f"{n}-{k}" for k, (n, _) in enumerate(KNOWN)])
def test_known_reproducers(name, mutations):
    seed = next(s for s in SEEDS if s.name == name)
    case = H.replay(seed, mutations)
    assert case.mutations == mutations
    res = H.run_case(case, timeout=CASE_TIMEOUT_S, memory_limit=_memory_limit(),
                     watchdog=(6 * CASE_TIMEOUT_S, sys.__stderr__, True))
    assert not res.failed, (f"{res.signature}\n  {case.describe()}\n  stderr: {res.stderr.strip()[:300]!r}\n"
                            f"{res.traceback or ''}")


@pytest.mark.skipif(not (H.SHARED_DATA / "krumm-networks").is_dir(),
                    reason=f"Krumm networks not found at {H.SHARED_DATA / 'krumm-networks'} (shared data absent)")
def test_fuzz_shared_krumm_networks():
    seeds = [s for s in H.all_seeds(shared=True) if s.command == "network" and s.name != "network:quadrilateral"]
    msgs = []
    for seed in seeds:
        failures, counts = _run_seed(seed, 8, 1.5)
        if failures:
            msgs.append(_explain(seed, failures, counts))
    assert not msgs, "\n".join(msgs)
