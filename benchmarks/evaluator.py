"""A solve's evaluators against each other: numpy throughout, heyoka's compiled function throughout, and auto.

    python benchmarks/evaluator.py --sizes 10,40,100 --rounds 3

For each n-chain (benchmarks/chain.py) and systems/double-pendulum.yaml: the numeric model is built once (through
holocon's caches), then one integration over [0, 10] with the defaults per evaluator, the evaluators interleaved
round by round; CPU seconds (time.process_time) of the integration alone, compiling included (heyoka's in-memory
cache of compiled code is cleared before each), medians over the rounds. heyoka is imported before the first round. Also printed: the evaluations, what auto chose (and after how many
evaluations), the compile time, and the largest difference of the samples against numpy's, relative to max(1, |y|),
next to numpy's own at rtol 1e-11 (the integration's error, which a chaotic motion amplifies).
Run with OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 and nothing else on the machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))

EVALUATORS = ("numpy", "heyoka", "auto")
TIGHTER = 1e-11  # numpy at this rtol: how far the integration's own error moves the samples (a chaotic chain's grows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10,40,100", help="chain lengths, comma-separated")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()

    import heyoka
    from chain import chain_yaml

    from holocon.io.load import load_system
    from holocon.numeric.cached import numeric_model
    from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values
    from holocon.numeric.integrate import _integrate

    cases = [("double-pendulum", REPO / "systems" / "double-pendulum.yaml")]
    with tempfile.TemporaryDirectory() as folder:
        for size in (int(text) for text in args.sizes.split(",")):
            path = Path(folder) / f"chain-{size}.yaml"
            path.write_text(chain_yaml(size))
            cases.append((f"{size}-chain", path))
        print("| system | evaluator | CPU s (median) | evaluations | compiled after | compile s | max deviation from numpy |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for name, path in cases:
            system = load_system(str(path))
            model = numeric_model(system, use_cache=True)
            info = model.info
            values = parameter_values(info, None)
            p = np.array([values[parameter.name] for parameter in info.parameters], dtype=float)
            state = consistent_initial_state(model, p, initial_values(info, values, None, model), [])
            times = np.linspace(0.0, 10.0, 101)
            seconds: dict[str, list[float]] = {evaluator: [] for evaluator in EVALUATORS}
            paths = {}
            for _ in range(args.rounds):
                for evaluator in EVALUATORS:
                    heyoka.llvm_state.clear_memcache()  # every round compiles anew (heyoka keeps compiled code per process)
                    started = time.process_time()
                    paths[evaluator] = _integrate(model, info.mu_value, p, state, times, 1e-10, 1e-12, "auto", None, evaluator)
                    seconds[evaluator].append(time.process_time() - started)
            reference = np.hstack([paths["numpy"].q, paths["numpy"].qd])
            tighter = _integrate(model, info.mu_value, p, state, times, TIGHTER, 1e-12, "auto", None, "numpy")
            own = float((np.abs(np.hstack([tighter.q, tighter.qd]) - reference) / np.maximum(1.0, np.abs(reference))).max())
            print(f"| {name} | numpy at rtol {TIGHTER:g} |  | {tighter.diagnostics['rhs_evaluations']} |  |  | {own:.1e} |")
            for evaluator in EVALUATORS:
                path_ = paths[evaluator]
                d = path_.diagnostics
                rows = np.hstack([path_.q, path_.qd])
                deviation = float((np.abs(rows - reference) / np.maximum(1.0, np.abs(reference))).max())
                note = str(d.get("evaluator_note", ""))
                after = note.split("after ")[1].split(" ")[0] if "after " in note else ""
                compile_s = note.split(" in ")[1].split(" s")[0] if " in " in note else ""
                print(f"| {name} | {evaluator} ({d['evaluator']}) | {statistics.median(seconds[evaluator]):.3f} | "
                      f"{d['rhs_evaluations']} | {after} | {compile_s} | {deviation:.1e} |")


if __name__ == "__main__":
    main()
