"""Output sets: a command's outputs appear all together or not at all.

:func:`sapgo.io.atomic.write_outputs` stages every file beside its target and
puts the set in place with SIGINT/SIGTERM held; a failure or an interruption
leaves the previous complete set (or nothing) and no temporary file. The
command line refuses an output that is one of its inputs. The last test
interrupts real ``sapgo`` processes at random moments.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.io import atomic
from sapgo.io.atomic import write_outputs

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "apollo15"


def tree(d: Path) -> dict[str, str]:
    """Every file below ``d`` (hidden ones too) with its content."""
    return {str(p.relative_to(d)): p.read_text() for p in sorted(d.rglob("*")) if p.is_file()}


def hidden(d: Path) -> list[Path]:
    return [p for p in d.rglob(".*")]


def copy_example(tmp_path: Path) -> Path:
    proj = tmp_path / "proj"
    shutil.copytree(EXAMPLE, proj)
    return proj / "model_18-23.toml"


def test_new_directory_appears_by_one_rename(tmp_path, monkeypatch):
    """A fresh --out directory is staged whole and renamed once: before that
    rename nothing of it exists."""
    seen = []
    real = os.rename

    def spy(src, dst):
        seen.append((Path(src).name.startswith(".out.sapgo-stage-"), Path(dst).exists()))
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "rename", spy)
    written = write_outputs({tmp_path / "out" / "a.txt": "a", tmp_path / "out" / "sub" / "b.txt": "b"})
    assert seen == [(True, False)]
    assert tree(tmp_path) == {"out/a.txt": "a", "out/sub/b.txt": "b"}
    assert written == [tmp_path / "out" / "a.txt", tmp_path / "out" / "sub" / "b.txt"]


def test_failed_commit_restores_the_previous_set(tmp_path, monkeypatch):
    """Into an existing directory: the third rename fails; the files already
    replaced get their old content back, new ones are removed, the other new
    tree is taken back, nothing temporary remains."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.txt").write_text("old a")
    (out / "b.txt").write_text("old b")
    real, calls = os.replace, []

    def flaky(src, dst):
        calls.append(Path(dst).name)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    with pytest.raises(OSError) as info:
        write_outputs({out / "a.txt": "new a", out / "b.txt": "new b", out / "c.txt": "new c",
                       tmp_path / "fresh" / "d.txt": "d"})
    assert info.value.filename == str(out / "c.txt")   # the target, not a temporary file
    assert tree(tmp_path) == {"out/a.txt": "old a", "out/b.txt": "old b"}
    assert hidden(tmp_path) == []


def test_unwritable_json_leaves_no_out_directory(tmp_path, capsys):
    """The JSON target cannot be written (its directory is a file): the fresh
    --out directory is not created either (it used to be left empty)."""
    project = copy_example(tmp_path)
    bad = tmp_path / "proj" / "model_18-23.csv" / "r.json"
    rc = main(["threed", str(project), "--out", str(tmp_path / "out"), "--json", str(bad), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert str(bad) in err and "Not a directory" in err and ".sapgo-stage" not in err
    assert not (tmp_path / "out").exists()
    assert hidden(tmp_path) == []


@pytest.mark.parametrize("target", ["json", "out"])
def test_output_that_is_an_input_is_refused(tmp_path, capsys, target):
    """--json naming the project's own table, or --out its own directory
    where a result file has the name of an input: refused, input unchanged."""
    project = copy_example(tmp_path)
    proj = project.parent
    (proj / "report.txt").write_text("not an input")
    before = tree(proj)
    if target == "json":
        argv = ["threed", str(project), "--json", str(proj / "model_18-23.csv"), "--quiet"]
    else:
        # threed writes control_points.csv among its tables: name the
        # project's ground table so and write the results into its directory.
        (proj / "ground_control.csv").rename(proj / "control_points.csv")
        project.write_text(project.read_text().replace('"ground_control.csv"', '"control_points.csv"'))
        before = tree(proj)
        argv = ["threed", str(project), "--out", str(proj), "--quiet"]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "it is an input of this run" in err
    assert tree(proj) == before


def test_out_naming_a_file_is_refused(tmp_path, capsys):
    project = copy_example(tmp_path)
    rc = main(["threed", str(project), "--out", str(project), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "is a file, not a directory" in err


def test_signal_during_commit_is_held_until_the_set_is_in_place(tmp_path, monkeypatch):
    """SIGINT arrives while the files are being renamed: it is delivered
    only after the whole set is in place."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.txt").write_text("old a")
    real, n = os.replace, []

    def interrupting(src, dst):
        n.append(dst)
        if len(n) == 1:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", interrupting)
    with pytest.raises(KeyboardInterrupt):
        write_outputs({out / "a.txt": "new a", out / "b.txt": "new b", tmp_path / "r.json": "{}"})
    assert tree(tmp_path) == {"out/a.txt": "new a", "out/b.txt": "new b", "r.json": "{}"}
    assert atomic.committed() == (out / "a.txt", out / "b.txt", tmp_path / "r.json")


def test_interrupt_after_commit_says_the_output_was_written(tmp_path, capsys, monkeypatch):
    project = copy_example(tmp_path)
    real = atomic._commit

    def commit_then_interrupt(*a):
        real(*a)
        os.kill(os.getpid(), signal.SIGINT)     # held until the commit block ends

    monkeypatch.setattr(atomic, "_commit", commit_then_interrupt)
    rc = main(["threed", str(project), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 130
    assert "output set was written completely" in err
    assert (tmp_path / "out" / "report.txt").exists()


def test_sigterm_in_process_is_status_143_and_cleans_up(tmp_path, capsys, monkeypatch):
    project = copy_example(tmp_path)
    real = os.fsync

    def terminate(fd):
        real(fd)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)

    monkeypatch.setattr(atomic.os, "fsync", terminate)
    rc = main(["threed", str(project), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 143 and "no output was written" in err
    assert not (tmp_path / "out").exists() and hidden(tmp_path) == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL or callable(signal.getsignal(signal.SIGTERM))


def _digest(d: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(d.rglob("*")):
        h.update(str(p.relative_to(d)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def interrupt_trials(tmp_path: Path, trials: int, seed: int = 0) -> dict[str, int]:
    """Run ``sapgo threed`` and interrupt it at a random moment, ``trials``
    times. The output set (a previous complete one exists at the start) must
    afterwards be exactly the previous set or exactly the new one, with no
    temporary file beside it. Returns counts of what was found."""
    project = copy_example(tmp_path)
    out, js = tmp_path / "out", tmp_path / "result.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    argv = [sys.executable, "-m", "sapgo.cli", "threed", str(project), "--out", str(out), "--json", str(js),
            "--quiet"]
    subprocess.run(argv, check=True, env=env)
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, env=env)
    duration = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    counts = {"old": 0, "new": 0}
    for k in range(trials):
        for p in out.iterdir():
            p.write_text("previous")
        js.write_text("previous")
        previous = (_digest(out), js.read_text())
        proc = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)
        time.sleep(rng.uniform(0.3, 1.1) * duration)
        proc.send_signal(signal.SIGINT if k % 2 else signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        assert "Traceback" not in err, err
        now = (_digest(out), js.read_text())
        leftovers = hidden(tmp_path)
        assert leftovers == [], leftovers
        if now == previous:
            counts["old"] += 1
        else:
            assert js.read_text() != "previous" and all(p.read_text() != "previous" for p in out.iterdir()), \
                f"trial {k}: a mix of old and new files ({err})"
            counts["new"] += 1
    return counts


def test_interrupted_processes_leave_a_whole_set(tmp_path):
    counts = interrupt_trials(tmp_path, trials=8)
    assert sum(counts.values()) == 8
