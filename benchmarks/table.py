"""`make bench`: run the speed benchmarks and print one table (figure, value, goal, met or not).

    python benchmarks/table.py [--only NAME] [--json PATH] [--full] [--repeat N]

Each benchmark script below is run as its own process with `--quick --json FILE` (`--full`
drops `--quick`) and writes a JSON list of rows
`{"figure", "value", "unit", "goal", "met", "note"}` (the contract is in docs/engine.md,
"The bench table"). A script that is not there is listed as not present; one that fails is
listed as FAILED with its exit status and last error line. Under the table, the load each
script ran under: the other processes' share of the cores and the hypervisor's steal while it
ran (`load.py`); a figure measured beside another job is not a quiet machine's. `--repeat N`
runs each script N times and shows per figure the run with the median value and the spread of
the N values (half of max - min, over the median): whether a figure repeats within +-5% run to
run on this machine. This is a report: it exits 0 unless asked for a script that does not exist.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from load import Load, Meter  # benchmarks/ is on sys.path when a script runs

HERE = Path(__file__).resolve().parent
SCRIPTS = (
    "engine_vs_evogym",
    "lazy_terrain",
    "vcpu_spells",
    "explore_throughput",
    "distill_throughput",
    "td3_throughput",
    "study_costs",
)
KEYS = ("figure", "value", "unit", "goal", "met", "note")


def write_rows(path: str, rows: list[dict]) -> None:
    """Write a script's rows for this table (a temporary file first: never half a file)."""
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(rows, f, indent=1)
    os.replace(tmp, path)


def run_script(
    name: str, full: bool, tmp: Path
) -> tuple[list[dict], str | None, float, Load | None]:
    """(rows, error or None, seconds, the load beside it) of one benchmark script."""
    path = HERE / f"{name}.py"
    if not path.is_file():
        return [], "not present", 0.0, None
    out = tmp / f"{name}.json"
    cmd = [sys.executable, str(path), "--json", str(out)] + ([] if full else ["--quick"])
    print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
    t0 = time.monotonic()
    with Meter() as meter:
        proc = subprocess.run(cmd, stdout=None, stderr=subprocess.PIPE, text=True)
    dt = time.monotonic() - t0
    rows, err = _rows(proc, out)
    return rows, err, dt, meter.load


def _rows(proc: subprocess.CompletedProcess, out: Path) -> tuple[list[dict], str | None]:
    if proc.stderr:
        sys.stderr.write(proc.stderr[-4000:])
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or [""])[-1]
        return [], f"FAILED (rc {proc.returncode}): {last}"
    try:
        rows = json.loads(out.read_text())
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise ValueError("not a JSON list of objects")
        rows = [{k: r.get(k) for k in KEYS} for r in rows]
    except (OSError, ValueError) as exc:
        return [], f"FAILED: no valid rows in {out.name} ({exc})"
    return rows, None


def combine_runs(runs: list[list[dict]]) -> list[dict]:
    """One row per figure from N runs' rows: the run with the median value (the lower middle
    for even N), its note followed by the N values' spread; `values` holds them all."""
    by: dict[str, list[dict]] = {}
    for rows in runs:
        for r in rows:
            by.setdefault(str(r["figure"]), []).append(r)
    out = []
    for group in by.values():
        num = [
            r for r in group if isinstance(r["value"], (int, float)) and math.isfinite(r["value"])
        ]
        if not num:
            out.append(dict(group[0], values=[r["value"] for r in group]))
            continue
        num.sort(key=lambda r: r["value"])
        mid = num[(len(num) - 1) // 2]
        vals = [float(r["value"]) for r in num]
        spread = (max(vals) - min(vals)) / 2 / abs(mid["value"]) if mid["value"] else float("nan")
        note = f"median of {len(num)} runs, spread +-{spread:.1%}"
        row = dict(mid, values=vals, spread=spread)
        row["note"] = f"{note}; {mid['note']}" if mid.get("note") else note
        out.append(row)
    return out


def _value(r: dict) -> str:
    v = r["value"]
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    unit = r.get("unit") or ""
    if isinstance(v, float):
        # unit costs are fractions of a second: 3 significant digits, not 2 decimals
        text = f"{v:.3g}" if 0 < abs(v) < 1 else f"{v:,.2f}".rstrip("0").rstrip(".")
    else:
        text = str(v)
    return f"{text}{unit}" if unit in ("x", "%") else f"{text} {unit}".strip()


def format_table(results: list[tuple]) -> str:
    """The table of (name, rows, error, seconds[, load]) results, then the load under each."""
    lines = []
    header = ("figure", "value", "goal", "met", "note")
    body = []
    for name, rows, err, *_ in results:
        if err:
            body.append((f"[{name}]", "", "", err, ""))
            continue
        for r in rows:
            met = {True: "yes", False: "NO", None: "-"}[
                r["met"] if r["met"] in (True, False) else None
            ]
            body.append(
                (str(r["figure"]), _value(r), str(r["goal"] or ""), met, str(r["note"] or ""))
            )
    widths = [max(len(x[i]) for x in [header, *body]) for i in range(4)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
    lines.append(fmt.format(*header))
    lines.append(fmt.format(*("-" * w for w in widths), "-" * 4))
    lines.extend(fmt.format(*row) for row in body)
    loads = [(r[0], r[4]) for r in results if len(r) > 4 and r[4] is not None]
    if loads:
        lines.append("load beside each script:")
        lines.extend(f"  {name}: {load.text()}" for name, load in loads)
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", action="append", choices=SCRIPTS, help="run only this script")
    ap.add_argument("--full", action="store_true", help="full runs instead of --quick")
    ap.add_argument("--json", help="also write all rows (with the script name) here")
    ap.add_argument(
        "--repeat", type=int, default=1, help="run each script N times: the median run, the spread"
    )
    args = ap.parse_args()
    if not 1 <= args.repeat <= 20:
        ap.error(f"--repeat must be in [1, 20]; got {args.repeat}")
    names = args.only or list(SCRIPTS)
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-") as tmp:
        for name in names:
            runs = [run_script(name, args.full, Path(tmp)) for _ in range(args.repeat)]
            err = next((e for _, e, _, _ in runs if e), None)
            rows = [] if err else runs[0][0]
            if not err and args.repeat > 1:
                rows = combine_runs([r for r, *_ in runs])
            # the busiest run's load: the figure is no quieter than that
            loads = [ld for *_, ld in runs if ld is not None]
            load = max(loads, key=lambda ld: ld.others) if loads else None
            results.append((name, rows, err, sum(dt for _, _, dt, _ in runs), load))
    print()
    print(format_table(results))
    print(
        f"({os.cpu_count()} cores; "
        + ", ".join(f"{n} {dt:.0f} s" for n, _, _, dt, _ in results if dt)
        + ")"
    )
    if args.json:
        doc = [{"script": n, **r} for n, rows, *_ in results for r in rows]
        doc += [{"script": n, "error": e} for n, _, e, *_ in results if e]
        doc += [{"script": n, "load": ld.as_dict()} for n, *_, ld in results if ld]
        tmp_path = f"{args.json}.tmp"
        with open(tmp_path, "w") as f:
            json.dump(doc, f, indent=1)
        os.replace(tmp_path, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
