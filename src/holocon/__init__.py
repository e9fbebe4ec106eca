"""holocon: equations of motion of systems with time-dependent holonomic constraints.

Data flows one way: load (YAML or Python -> System) -> derive (System -> Derivation) -> solve, sweep or
linearize -> render (text, LaTeX, JSON, code, reports). The public API is the functions and records named
here; the stage packages (io, symbolic, numeric, analysis, render) are the implementation.
"""

from holocon._api import as_system, derive, export, linearize, report, solve, sweep
from holocon.errors import DerivationError, HoloconError, SolveError, SystemFileError, UsageError
from holocon.model import Derivation, Drawing, Parameter, Shape, Solution, System

__version__ = "0.1.0"

# Names whose modules import sympy: resolved on first use, so that `import holocon` (and a cached solve)
# stays free of sympy, numpy and scipy.
_LAZY = {
    "parse_expression": "holocon.io.expr", "to_text": "holocon.io.expr",
    "builtin_systems": "holocon.io.load", "load_system": "holocon.io.load", "load_system_text": "holocon.io.load",
    "with_mu": "holocon.symbolic.derive", "system": "holocon.io.build",
    "Linearization": "holocon.analysis.linearize", "SweepResult": "holocon.analysis.sweep",
    "export_code": "holocon.render.export", "ReportError": "holocon.render.report", "write_report": "holocon.render.report",
}


def __getattr__(name: str) -> object:
    """The public names whose modules load sympy, imported on first use."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'holocon' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "Derivation",
    "DerivationError",
    "Drawing",
    "HoloconError",
    "Linearization",
    "Parameter",
    "ReportError",
    "Shape",
    "Solution",
    "SolveError",
    "SweepResult",
    "System",
    "SystemFileError",
    "UsageError",
    "__version__",
    "as_system",
    "builtin_systems",
    "derive",
    "export",
    "export_code",
    "linearize",
    "load_system",
    "load_system_text",
    "parse_expression",
    "report",
    "solve",
    "sweep",
    "system",
    "to_text",
    "with_mu",
    "write_report",
]
