"""holocon: equations of motion of systems with time-dependent holonomic constraints.

Data flows one way: load (YAML -> System) -> derive (System -> Derivation) -> solve (-> Solution)
-> render (text, LaTeX, JSON).
"""

from holocon.derive import derive, with_mu
from holocon.errors import DerivationError, HoloconError, SolveError, SystemFileError, UsageError
from holocon.expr import parse_expression, to_text
from holocon.load import builtin_systems, load_system, load_system_text
from holocon.model import Derivation, Parameter, Solution, System

__version__ = "0.1.0"

__all__ = [
    "Derivation",
    "DerivationError",
    "HoloconError",
    "Parameter",
    "Solution",
    "SolveError",
    "System",
    "SystemFileError",
    "UsageError",
    "__version__",
    "builtin_systems",
    "derive",
    "load_system",
    "load_system_text",
    "parse_expression",
    "to_text",
    "with_mu",
]
