"""Frozen records that flow between the stages: System, Derivation, Solution."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING

from holocon.errors import SourcePosition

if TYPE_CHECKING:  # sympy only in annotations: a cached solve reads records without importing it
    import sympy


def frozen_mapping(items: Mapping | None = None) -> Mapping:
    """A read-only mapping (keeps insertion order)."""
    return MappingProxyType(dict(items or {}))


@dataclass(frozen=True)
class Parameter:
    """A constant of the system, with its default value (None when the file leaves it open)."""

    name: str
    symbol: sympy.Symbol
    value: float | None
    description: str = ""
    unit: str = ""  # canonical unit text (holocon.io.units), "" when the file gives none


@dataclass(frozen=True)
class Shape:
    """One element of a drawing: a rod, string, spring, line, mass, trace, circle or rectangle through named points, or a curve."""

    kind: str  # one of holocon.io.load.DRAW_SHAPES
    points: tuple[str, ...]  # names of Drawing.points (none for a curve)
    radius: sympy.Expr | None = None  # circle only
    angle: sympy.Expr | None = None  # circle: a marker at this angle (rad, counter-clockwise from +x); rectangle: its turn
    width: sympy.Expr | None = None  # rectangle only: its sides before the turn by `angle`
    height: sympy.Expr | None = None
    curve: tuple[sympy.Expr, sympy.Expr] | None = None  # curve only: x and y as expressions of `along`
    along: sympy.Symbol | None = None  # curve only: its parameter s
    span: tuple[sympy.Expr, sympy.Expr] | None = None  # curve only: the range of s
    samples: int = 0  # curve only: points drawn along it


@dataclass(frozen=True)
class Drawing:
    """The optional `draw:` key: named points (x, y) as expressions of coordinates, parameters and time, and shapes."""

    points: tuple[tuple[str, sympy.Expr, sympy.Expr], ...]  # name, x, y
    shapes: tuple[Shape, ...]
    follow: str | None = None  # a point the view moves with, or None for a view that holds the whole motion
    width: sympy.Expr | None = None  # the view's width (and height), in the drawing's length unit
    height: sympy.Expr | None = None


class SystemLookups:
    """Look-ups shared by System and its sympy-free summary numeric.SystemInfo (both have parameters and positions)."""

    parameters: tuple
    positions: Mapping[str, SourcePosition]

    @property
    def parameter_values(self) -> Mapping[str, float | None]:
        """Parameter name -> default value."""
        return {parameter.name: parameter.value for parameter in self.parameters}

    def position(self, key: str) -> SourcePosition | None:
        """Where `key` (a dotted path such as 'constraints.0') stands in the file."""
        while key:
            if key in self.positions:
                return self.positions[key]
            key = key.rpartition(".")[0]
        return self.positions.get("", None)


@dataclass(frozen=True)
class System(SystemLookups):
    """A validated system file: every expression already in coordinates, velocities and t."""

    name: str
    source: str
    time: sympy.Symbol
    mu: sympy.Symbol
    coordinates: tuple[sympy.Symbol, ...]
    velocities: tuple[sympy.Symbol, ...]
    accelerations: tuple[sympy.Symbol, ...]
    lagrangian0: sympy.Expr  # the natural Lagrangian L0 = T - V
    kinetic: sympy.Expr | None = None
    potential: sympy.Expr | None = None
    constraints: tuple[sympy.Expr, ...] = ()  # f_k(q, t), each meaning f_k = 0
    forces: tuple[sympy.Expr, ...] = ()  # Q_i, one per coordinate
    parameters: tuple[Parameter, ...] = ()
    mu_value: float = 0.0
    title: str = ""
    description: str = ""
    definitions: tuple[tuple[str, sympy.Expr], ...] = ()  # name -> expression in coordinates
    independent: tuple[sympy.Symbol, ...] | None = None
    initial: Mapping[str, sympy.Expr] = field(default_factory=frozen_mapping)  # "q"/"dot(q)" -> value
    positions: Mapping[str, SourcePosition] = field(default_factory=frozen_mapping)  # key path -> place
    text: str = ""  # the file's text, for `show` and cache keys
    drawing: Drawing | None = None  # the `draw:` key, for `solve --animate`; derivations never read it
    # name -> canonical unit text: the time, coordinates, parameters, definitions and the derived keys
    # ("dot(q)", "ddot(q)", "lambda_k", "f_k", "Q(q)", "p(q)", "energy", "mu"); empty when the file gives no units
    units: Mapping[str, str] = field(default_factory=frozen_mapping)
    warnings: tuple[str, ...] = ()  # notes from loading, for stderr (units given for some names only)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """Coordinate names in file order."""
        return tuple(symbol.name for symbol in self.coordinates)

    @property
    def multiplier_names(self) -> tuple[str, ...]:
        """lambda_1 ... lambda_m, in the order of the constraints."""
        return tuple(f"lambda_{index + 1}" for index in range(len(self.constraints)))

    def to_yaml(self) -> str:
        """The system as system-file text (expressions through holocon's printer) that loads to an equal System."""
        from holocon.io.build import to_yaml

        return to_yaml(self)



@dataclass(frozen=True)
class Equation:
    """One Euler-Lagrange equation: lhs = d/dt dL/dqdot - dL/dq, rhs = exp(mu t) Q + sum lambda df/dq."""

    coordinate: sympy.Symbol
    lhs: sympy.Expr
    rhs: sympy.Expr


@dataclass(frozen=True)
class MuZero:
    """The mu -> 0 limit and whether it matches the derivation from L0 alone."""

    accelerations: tuple[sympy.Expr, ...]
    multipliers: tuple[sympy.Expr, ...]
    agrees_with_natural_lagrangian: bool


@dataclass(frozen=True)
class Derivation:
    """Everything derived from a System; expressions are sympy, written on the constraint manifold."""

    system: System
    mu: sympy.Expr  # the symbol mu, or the number forced by --mu
    lagrangian: sympy.Expr  # L = L0 * exp(mu t)
    multiplier_symbols: tuple[sympy.Symbol, ...]
    equations: tuple[Equation, ...]
    accelerations: tuple[sympy.Expr, ...]  # qdd_i on the manifold
    multipliers: tuple[sympy.Expr, ...]  # lambda_k on the manifold
    constraint_forces: tuple[sympy.Expr, ...]  # sum_k lambda_k df_k/dq_i
    momenta: tuple[sympy.Expr, ...]  # p_i = dL/dqdot_i
    independent: tuple[sympy.Symbol, ...]
    dependent_velocities: Mapping[sympy.Symbol, sympy.Expr]  # eliminated velocity -> expression
    mass_matrix: sympy.Matrix  # of L0: d2 L0 / dqdot_i dqdot_j
    constraint_jacobian: sympy.Matrix  # df_k/dq_i
    mu_zero: MuZero
    canonical: object | None = None  # holocon.symbolic.canonical.Canonical, when derived
    # "explicit": accelerations and multipliers solved; "mass_matrix": left implicit in
    # M qdd - J^T Lambda = forcing, J qdd = -constraint_bias, lambda_k = Lambda_k exp(mu t)
    form: str = "explicit"
    forcing: tuple[sympy.Expr, ...] = ()  # Q_i - E_i at qdd = 0 (E_i the equation over exp(mu t)), mu symbolic
    constraint_bias: tuple[sympy.Expr, ...] = ()  # c_k = d^2 f_k/dt^2 at qdd = 0
    solve_budget: float | None = None  # the CPU seconds an exact solve ran past (the form is then "mass_matrix"), else None
    explicit_operations: int | None = None  # the solved form's size that made derive keep the mass-matrix form, else None
    explicit_terms: int | None = None  # explicit_estimate of the exact solve where derive measured it (the form note reads it)
    # results written through the file's definitions where shorter (holocon.symbolic.abbreviate), keyed
    # "accelerations.q", "multipliers.lambda_k", "constraint_forces.q", "mu_zero.accelerations.q", ...; the
    # fields above keep the expanded forms
    abbreviated: Mapping[str, sympy.Expr] = field(default_factory=frozen_mapping)

    @property
    def mu_value(self) -> float | None:
        """The number forced for mu, or None while it is symbolic."""
        import sympy

        return None if isinstance(self.mu, sympy.Symbol) else float(self.mu)

    def to_json(self, lines: bool = False) -> str:
        """The document `holocon derive -f json` prints (one line, as `-f jsonl`, when `lines`)."""
        from holocon.render.json import render_derivation

        return render_derivation(self, lines)

    # Jupyter shows the report typeset (holocon.render.notebook); IPython's text form is the plain report.
    def _repr_markdown_(self) -> str:
        from holocon.render.notebook import derivation_markdown

        return derivation_markdown(self)

    def _repr_latex_(self) -> str:
        from holocon.render.notebook import derivation_latex

        return derivation_latex(self)

    def _repr_pretty_(self, printer, cycle: bool) -> None:
        from holocon.render.notebook import derivation_text

        printer.text(derivation_text(self))


@dataclass(frozen=True)
class Solution:
    """The motion of a system for one value of mu: samples, closed form and diagnostics."""

    system: System
    mu: float
    parameters: Mapping[str, float]
    initial: Mapping[str, float]  # consistent initial state actually used
    times: tuple[float, ...]
    samples: Mapping[str, tuple[float, ...]]  # "q", "dot(q)", "lambda_k" -> values at times
    closed_form: Mapping[str, sympy.Expr] | None
    diagnostics: Mapping[str, object]
    warnings: tuple[str, ...] = ()  # notes for stderr, e.g. how the initial state was made consistent
    # plot points from the integrator's dense output: "t" and the sample keys (empty unless asked for)
    dense: Mapping[str, tuple[float, ...]] = field(default_factory=frozen_mapping)

    def to_pandas(self):
        """The samples as a pandas DataFrame: one row per sample, indexed by time."""
        from holocon.render.notebook import solution_frame

        return solution_frame(self)

    def to_xarray(self):
        """The samples as an xarray Dataset along the time dimension."""
        from holocon.render.notebook import solution_dataset

        return solution_dataset(self)

    def to_json(self, lines: bool = False) -> str:
        """The document `holocon solve -f json` prints (one line, as `-f jsonl`, when `lines`)."""
        from holocon.render.json import render_solution

        return render_solution(self, lines)

    def _repr_markdown_(self) -> str:
        from holocon.render.notebook import solution_markdown

        return solution_markdown(self)

    def _repr_latex_(self) -> str:
        from holocon.render.notebook import solution_latex

        return solution_latex(self)

    def _repr_pretty_(self, printer, cycle: bool) -> None:
        from holocon.render.notebook import solution_text

        printer.text(solution_text(self))
