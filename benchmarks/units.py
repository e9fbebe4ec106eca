"""The cost of the unit check (issue 24): loading a system file with units against the same file without.

    python benchmarks/units.py --runs 7

Both texts are loaded in one process, interleaved round by round (the first round warms the unit table and is
dropped); the table gives the median load time of each and their ratio, for every systems/*.yaml (its units
stripped for the "without" side) and for all of them together.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "src"))

from holocon.io.load import load_system_text


def without_units(text: str) -> str:
    """The file's text with its `units:` line and every parameter's `unit:` removed."""
    return re.sub(r"(?m)unit: [^,}]+(, )?|^units: .*\n", "", text)


def timed(text: str) -> float:
    """Seconds to load `text` once."""
    started = time.perf_counter()
    load_system_text(text)
    return time.perf_counter() - started


def main() -> None:
    """Print the Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    runs = parser.parse_args().runs
    files = sorted((REPO / "systems").glob("*.yaml"))
    texts = {path.stem: path.read_text(encoding="utf-8") for path in files}
    plain = {name: without_units(text) for name, text in texts.items()}
    for name, text in texts.items():
        assert load_system_text(text).units and not load_system_text(plain[name]).units, name
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in texts}
    for _ in range(runs):
        for name, text in texts.items():
            times[name].append((timed(text), timed(plain[name])))
    print("| file | with units (ms) | without (ms) | ratio |\n|---|---|---|---|")
    total_with = total_without = 0.0
    for name, pairs in times.items():
        with_units = statistics.median(pair[0] for pair in pairs) * 1e3
        without = statistics.median(pair[1] for pair in pairs) * 1e3
        total_with, total_without = total_with + with_units, total_without + without
        print(f"| {name} | {with_units:.1f} | {without:.1f} | {with_units / without:.2f} |")
    print(f"| all {len(texts)} | {total_with:.0f} | {total_without:.0f} | {total_with / total_without:.2f} |")


if __name__ == "__main__":
    main()
