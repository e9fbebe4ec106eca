"""An N x N grid sweep of the double pendulum through the command line: wall time, CPU time and peak memory.

    python benchmarks/grid.py [--sizes 100 200] [--jobs 2] [--engine dop853|compiled|taylor] [--format parquet] [--t-end 10]

Each size runs `holocon sweep double-pendulum --initial x1=-0.45:0.45:N --initial x2=-0.5:0.5:N --t-end 10
--samples 2 --jobs 2 -o FILE` (end state only: the rows; 2 samples, the start and the end) in a subprocess. Every
x1, x2 of that grid is consistent (|x2 - x1| <= l2 = 1), so the runs measure the integration, not the diagnosis
of failures. While it runs, the resident memory of the whole process tree (the command, its Dask nanny and worker
processes) is sampled with psutil every 0.2 s; progress is read from the part files a Parquet sweep writes as its
batches finish. Prints one line per size, a JSON line, and the time of 1000 x 1000 runs extrapolated linearly
from the two largest sizes (an extrapolation, labelled so: nothing here runs 10^6 runs unless --sizes 1000). Per
process (the command, which hosts the Dask scheduler; each nanny; each worker) it also reports the resident size when
a quarter of the runs are done and its peak after that, until every run's part file is written and with the
assembly of the Parquet file from its parts (one row group in memory at a time): the growth with the number of
runs, start-up excluded.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def command(size: int, args: argparse.Namespace, output: Path) -> list[str]:
    """The holocon sweep command line of one grid."""
    return [
        sys.executable, "-m", "holocon", "sweep", "double-pendulum",
        "--initial", f"x1=-0.45:0.45:{size}", "--initial", f"x2=-0.5:0.5:{size}",
        "--t-end", str(args.t_end), "--samples", "2", "--jobs", str(args.jobs), "--engine", args.engine,
        "--format", args.format, "-o", str(output), "-q",
    ]


def tree_rss(process) -> int:
    """Resident bytes of a process and all its descendants (those that vanish meanwhile count 0)."""
    return sum(process_rss(process).values())


def process_rss(process) -> dict[str, int]:
    """Resident bytes of the command's process and of each descendant, by role ("command", "nanny-PID", "worker-PID")."""
    import psutil

    try:
        members = [process, *process.children(recursive=True)]
    except psutil.NoSuchProcess:
        return {}
    found = {}
    for member in members:
        try:
            role = "command" if member.pid == process.pid else ("nanny" if member.children() else "worker")
            found[f"{role}-{member.pid}" if role != "command" else role] = member.memory_info().rss
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


def runs_done(output: Path) -> int:
    """Runs in the part files of a Parquet sweep (named runs-FIRST-LAST.parquet)."""
    parts = output.parent / f".{output.name}.parts"
    done = 0
    for part in parts.glob("runs-*.parquet") if parts.is_dir() else ():
        first, last = part.stem.split("-")[1:3]
        done += int(last) - int(first) + 1
    return done


def measure(size: int, args: argparse.Namespace, directory: Path) -> dict[str, object]:
    """Run one grid and sample its memory; the seconds, the peak and the rows written."""
    import psutil

    output = directory / f"grid-{size}.{args.format}"
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    child = subprocess.Popen(command(size, args, output), env=environment, stderr=subprocess.PIPE, text=True)
    process = psutil.Process(child.pid)
    peak, samples, shown = 0, [], started
    # per process: its resident size when a quarter of the runs are done and its peak after (growth with the runs)
    quarter: dict[str, int] = {}
    peaks: dict[str, int] = {}
    at_end: dict[str, int] = {}  # the peaks once every run's part is written: what follows is the assembly
    done = 0
    while child.poll() is None:
        by_process = process_rss(process)
        rss = sum(by_process.values())
        peak = max(peak, rss)
        for name, value in by_process.items():
            peaks[name] = max(peaks.get(name, 0), value)
        now = time.perf_counter()
        samples.append((round(now - started, 1), rss))
        if now - shown >= args.every or not quarter or not at_end:
            done = runs_done(output)
            if not quarter and done >= size * size // 4:
                quarter = dict(by_process)
                peaks = dict(by_process)
            if quarter and not at_end and done >= size * size:
                at_end = dict(peaks)
        if now - shown >= args.every:
            shown = now
            print(f"  N={size}: {done:,}/{size * size:,} runs, {now - started:.0f} s, {rss / 2**20:.0f} MiB now,"
                  f" {peak / 2**20:.0f} MiB peak, load {os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)
        time.sleep(0.2)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    errors = child.stderr.read() if child.stderr else ""
    rows = failed = None
    if args.format == "parquet" and output.is_file():
        import pyarrow.parquet as pq

        table = pq.read_table(output, columns=["status"])
        rows, failed = table.num_rows, sum(status != "ok" for status in table.column("status").to_pylist())
    return {
        "size": size, "runs": size * size, "exit_status": child.returncode, "wall_seconds": wall,
        "cpu_seconds": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        "peak_tree_rss_mib": peak / 2**20, "rows": rows, "failed": failed, "stderr": errors.strip()[-500:],
        "rss_median_mib": sorted(rss for _, rss in samples)[len(samples) // 2] / 2**20 if samples else None,
        "rss_at_quarter_mib": {name: value / 2**20 for name, value in quarter.items()},
        "peak_after_quarter_mib": {name: value / 2**20 for name, value in peaks.items() if name in quarter},
        "peak_until_all_parts_mib": {name: value / 2**20 for name, value in at_end.items() if name in quarter},
        "load_average_end": os.getloadavg(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 200])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--engine", choices=("dop853", "compiled", "taylor"), default="dop853")
    parser.add_argument("--format", choices=("parquet", "csv"), default="parquet")
    parser.add_argument("--t-end", type=float, default=10.0)
    parser.add_argument("--every", type=float, default=10.0, help="Seconds between progress lines.")
    parser.add_argument("--keep", type=Path, default=None, help="Write the outputs here (default: a temporary directory).")
    args = parser.parse_args()

    results = []
    with tempfile.TemporaryDirectory() as scratch:
        directory = args.keep or Path(scratch)
        directory.mkdir(parents=True, exist_ok=True)
        for size in args.sizes:
            result = measure(size, args, directory)
            results.append(result)
            print(f"N={size:5} {result['runs']:>9,} runs: {result['wall_seconds']:8.1f} s wall, {result['cpu_seconds']:8.1f} s CPU,"
                  f" {1e3 * result['wall_seconds'] / result['runs']:.3f} ms/run wall, peak {result['peak_tree_rss_mib']:.0f} MiB"
                  f" (median {result['rss_median_mib'] or 0:.0f}), exit {result['exit_status']}, rows {result['rows']}, failed {result['failed']}",
                  flush=True)
            for label, peaks in (("until every part is written", result["peak_until_all_parts_mib"]), ("with the assembly", result["peak_after_quarter_mib"])):
                growth = {name: peaks[name] - value for name, value in result["rss_at_quarter_mib"].items() if name in peaks}
                print(f"  peak growth after a quarter of the runs, {label}, MiB: "
                      + ", ".join(f"{name} {value:+.1f}" for name, value in sorted(growth.items())), flush=True)
            if result["exit_status"]:
                print(result["stderr"], file=sys.stderr)
    summary: dict[str, object] = {"engine": args.engine, "jobs": args.jobs, "format": args.format, "t_end": args.t_end, "results": results}
    usable = [r for r in results if r["exit_status"] == 0]
    if len(usable) >= 2:
        small, large = sorted(usable, key=lambda r: r["runs"])[-2:]
        per_run = (large["wall_seconds"] - small["wall_seconds"]) / (large["runs"] - small["runs"])
        fixed = large["wall_seconds"] - per_run * large["runs"]
        summary["extrapolated_1e6_wall_seconds"] = fixed + per_run * 1_000_000
        summary["marginal_ms_per_run"] = 1e3 * per_run
        print(f"EXTRAPOLATION (not a measurement): 1000 x 1000 runs ~ {summary['extrapolated_1e6_wall_seconds'] / 3600:.2f} h wall"
              f" ({1e3 * per_run:.3f} ms per extra run from N={small['size']} to N={large['size']}, {fixed:.0f} s fixed)")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
