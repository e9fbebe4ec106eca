"""holocon: equations of motion of systems with time-dependent holonomic constraints.

Data flows one way: load (YAML -> System) -> derive (System -> Derivation) -> solve (-> Solution)
-> render (text, LaTeX, JSON).
"""

import importlib
import os
import sys
import types


class _CallableModule(types.ModuleType):
    """The module holocon.solve, callable as its own solve function: holocon.solve(system, ...)."""

    def __call__(self, system, /, *args, **kwargs):
        if isinstance(system, (str, os.PathLike)):  # a path or a built-in name (loading it imports sympy)
            system = importlib.import_module("holocon.load").as_system(system)
        return self.solve(system, *args, **kwargs)


class _Package(types.ModuleType):
    """The holocon package: whichever way holocon.solve is imported, the name stays callable."""

    def __setattr__(self, name: str, value: object) -> None:
        # the import system binds a submodule on its package with setattr once it has run
        if name == "solve" and isinstance(value, types.ModuleType) and not isinstance(value, _CallableModule):
            value.__class__ = _CallableModule
        elif name in _EXPORTS and isinstance(value, types.ModuleType) and value.__name__ == _EXPORTS[name]:
            value = getattr(value, name)  # holocon.derive, once imported as a module, stays the function
        super().__setattr__(name, value)


# First, before any submodule is imported: `import holocon` stays free of numpy and scipy, which
# holocon.solve loads, so the solve function is reached lazily through __getattr__ below.
sys.modules[__name__].__class__ = _Package

__version__ = "0.1.0"

# The public names resolve on first use too, so that importing a submodule (holocon.cli, holocon.numeric)
# does not load sympy: a cached `holocon solve` runs on numpy and scipy alone.
_EXPORTS = {
    "derive": "holocon.derive", "with_mu": "holocon.derive",
    "DerivationError": "holocon.errors", "HoloconError": "holocon.errors", "SolveError": "holocon.errors",
    "SystemFileError": "holocon.errors", "UsageError": "holocon.errors",
    "parse_expression": "holocon.expr", "to_text": "holocon.expr",
    "as_system": "holocon.load", "builtin_systems": "holocon.load", "load_system": "holocon.load",
    "load_system_text": "holocon.load",
    "linearize": "holocon.linearize", "Linearization": "holocon.linearize",
    "Derivation": "holocon.model", "Parameter": "holocon.model", "Solution": "holocon.model", "System": "holocon.model",
    "Drawing": "holocon.model", "Shape": "holocon.model",
    "export_code": "holocon.export", "ReportError": "holocon.report", "write_report": "holocon.report",
}


def __getattr__(name: str) -> object:
    """holocon.solve and holocon.sweep (callable modules) and the public names, imported on first use."""
    if name in ("solve", "sweep"):
        return importlib.import_module(f"holocon.{name}")
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'holocon' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS, "solve", "sweep"})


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
    "System",
    "SystemFileError",
    "UsageError",
    "__version__",
    "as_system",
    "builtin_systems",
    "derive",
    "export_code",
    "linearize",
    "load_system",
    "load_system_text",
    "parse_expression",
    "solve",
    "sweep",
    "to_text",
    "with_mu",
    "write_report",
]
