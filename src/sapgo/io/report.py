"""What every sapgo report shares: the verdicts at its top and JSON output."""

from __future__ import annotations

import csv
import io
import json
from typing import Any

import numpy as np


def csv_table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """CSV text with a header; floats to 10 significant digits, None as an empty cell."""
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(columns)
    for r in rows:
        wr.writerow(["" if r.get(c) is None else f"{r[c]:.10g}" if isinstance(r[c], float) else r[c]
                     for c in columns])
    return buf.getvalue()


def verdict_lines(summary: dict[str, Any]) -> str:
    """The verdict ladder (headline, then one line per rung) and any warnings.

    ``summary["verdict"]`` is :meth:`sapgo.lsq.Verdict.as_dict`; the text is
    rebuilt from it so that a report made from JSON reads the same."""
    v = summary["verdict"]
    mark = {"reliable": "pass", "caution": "CAUTION", "not reliable": "FAIL"}
    names = {"convergence": "convergence", "redundancy": "redundancy", "sigma0": "σ0 test",
             "wong": "Wong's test", "geometry": "geometry"}
    lines = [f"VERDICT: {v['words']}"]
    lines += [f"  {names.get(r['rung'], r['rung']):<12} {mark[r['level']]:<8} {r['text']}" for r in v["reasons"]]
    lines += [f"WARNING: {note}" for note in summary.get("warnings", [])]
    return "\n".join(lines) + "\n"


def _plain(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def _finite(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)) and not np.isfinite(obj):
        return None
    return obj


def to_json(summary: dict[str, Any]) -> str:
    """JSON text of a summary; NumPy scalars and arrays become plain numbers
    and lists, NaN and infinity become null (JSON has neither)."""
    return json.dumps(_finite(summary), indent=2, ensure_ascii=False, default=_plain, allow_nan=False) + "\n"
