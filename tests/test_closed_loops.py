"""The closed kinematic loops (systems/four-bar.yaml, systems/slider-crank.yaml) against independent routes.

Four-bar: the loop closure is solved numerically for theta2, theta3 at each crank angle theta1 (the
geometric construction, refined by Newton's method), the kinematic coefficients K = d(theta2,
theta3)/d(theta1) come from the velocity closure, and the one-coordinate Lagrangian
L = (M(theta1) dot(theta1)^2/2 - V(theta1)) exp(mu t) is built from the rods' centre velocities.
Its Euler-Lagrange equation M theta1'' + M'/2 theta1'^2 + mu M theta1' + V' = 0 needs M' and V', taken
by complex-step differentiation (exact to rounding, not a difference quotient). The multipliers are
checked against the pin force at the coupler-rocker joint from Newton-Euler on the rocker and the
coupler.

Slider-crank: the mechanism's motion phi(t), x(t) is known in closed form from the loop closure; the
pendulum on the slider has the one-coordinate equation of a horizontally shaken pendulum. The
multipliers are the force at the rod-slider pin: its x component from the horizontal momentum of
the slider and bob, and the driving torque from the energy balance, torque * omega = dE/dt + the mu
power.

Nothing here uses holocon's derivation: only its results (accelerations, multipliers, solve, linearize,
export) are compared, at random consistent states (1e-9) and along trajectories (1e-7). The sign
convention is holocon's, d/dt dL/dqdot - dL/dq = sum_k lambda_k df_k/dq, so lambda = -exp(mu t) F for
the force F that the cut joint carries (see the module's functions).
"""

from __future__ import annotations

import cmath
import math
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy
import pytest
from conftest import SYSTEMS_DIR, derived, loaded
from helpers import derived_values, invoke
from scipy.integrate import solve_ivp

import holocon
from holocon.symbolic.derive import derive

FOUR_BAR = SYSTEMS_DIR / "four-bar.yaml"
SLIDER_CRANK = SYSTEMS_DIR / "slider-crank.yaml"
POINTS = 5
TOLERANCE = 1e-9
TRAJECTORY_TOLERANCE = 1e-7
STEP = 1e-30  # complex step: f'(x) = Im f(x + i STEP) / STEP, with no cancellation


def _parameters(path: Path) -> dict[str, float]:
    return {parameter.name: float(parameter.value) for parameter in loaded(str(path)).parameters}


def _complex_step(function: Callable[[complex], complex], x: float) -> float:
    return function(complex(x, STEP)).imag / STEP


def _close(got: float, want: float, tolerance: float = TOLERANCE) -> bool:
    return abs(got - want) <= tolerance * max(1.0, abs(want))


# ---------------------------------------------------------------------------------------------------
# The four-bar's minimal-coordinate route


@dataclass(frozen=True)
class FourBar:
    """Lengths, masses and gravity of the linkage (ground pivots at (0, 0) and (d, 0))."""

    a: float
    b: float
    c: float
    d: float
    m1: float
    m2: float
    m3: float
    g: float

    def closure(self, theta1: complex) -> tuple[complex, complex]:
        """theta2, theta3 on the file's branch (rocker pin above the line from crank pin to ground pivot)."""
        real = theta1.real if isinstance(theta1, complex) else theta1
        bx, by = self.a * math.cos(real), self.a * math.sin(real)
        dx, dy = self.d - bx, -by
        diagonal = math.hypot(dx, dy)
        theta2 = math.atan2(dy, dx) + math.acos((self.b**2 + diagonal**2 - self.c**2) / (2 * self.b * diagonal))
        theta3 = math.atan2(by + self.b * math.sin(theta2), bx + self.b * math.cos(theta2) - self.d)
        t2, t3 = complex(theta2), complex(theta3)
        for _ in range(4):  # Newton on the loop closure, in complex arithmetic for the complex step
            f1 = self.a * cmath.cos(theta1) + self.b * cmath.cos(t2) - self.d - self.c * cmath.cos(t3)
            f2 = self.a * cmath.sin(theta1) + self.b * cmath.sin(t2) - self.c * cmath.sin(t3)
            j11, j12 = -self.b * cmath.sin(t2), self.c * cmath.sin(t3)
            j21, j22 = self.b * cmath.cos(t2), -self.c * cmath.cos(t3)
            det = j11 * j22 - j12 * j21
            t2, t3 = t2 - (j22 * f1 - j12 * f2) / det, t3 - (j11 * f2 - j21 * f1) / det
        return t2, t3

    def coefficients(self, theta1: complex) -> tuple[complex, complex]:
        """K2, K3: d(theta2)/d(theta1) and d(theta3)/d(theta1) from the velocity closure."""
        t2, t3 = self.closure(theta1)
        j11, j12 = -self.b * cmath.sin(t2), self.c * cmath.sin(t3)
        j21, j22 = self.b * cmath.cos(t2), -self.c * cmath.cos(t3)
        r1, r2 = self.a * cmath.sin(theta1), -self.a * cmath.cos(theta1)  # -(d f / d theta1)
        det = j11 * j22 - j12 * j21
        return (j22 * r1 - j12 * r2) / det, (j11 * r2 - j21 * r1) / det

    def mass(self, theta1: complex) -> complex:
        """M(theta1) = 2 T / dot(theta1)^2: each rod's centre speed and spin per unit crank speed."""
        t2, _ = self.closure(theta1)
        k2, k3 = self.coefficients(theta1)
        crank = (self.a / 2) ** 2 + self.a**2 / 12
        vx = -self.a * cmath.sin(theta1) - self.b / 2 * k2 * cmath.sin(t2)
        vy = self.a * cmath.cos(theta1) + self.b / 2 * k2 * cmath.cos(t2)
        coupler = vx**2 + vy**2 + self.b**2 / 12 * k2**2
        rocker = ((self.c / 2) ** 2 + self.c**2 / 12) * k3**2
        return self.m1 * crank + self.m2 * coupler + self.m3 * rocker

    def potential(self, theta1: complex) -> complex:
        """V(theta1): the heights of the three rods' centres."""
        t2, t3 = self.closure(theta1)
        heights = (
            self.m1 * self.a / 2 * cmath.sin(theta1)
            + self.m2 * (self.a * cmath.sin(theta1) + self.b / 2 * cmath.sin(t2))
            + self.m3 * self.c / 2 * cmath.sin(t3)
        )
        return self.g * heights

    def force(self, theta1: complex) -> complex:
        """V'(theta1) by the chain rule through the kinematic coefficients (analytic, for a complex step of it)."""
        t2, t3 = self.closure(theta1)
        k2, k3 = self.coefficients(theta1)
        return self.g * (
            self.m1 * self.a / 2 * cmath.cos(theta1)
            + self.m2 * (self.a * cmath.cos(theta1) + self.b / 2 * cmath.cos(t2) * k2)
            + self.m3 * self.c / 2 * cmath.cos(t3) * k3
        )

    def crank_acceleration(self, theta1: float, omega1: float, mu: float) -> float:
        """theta1'' from d/dt dL/d(theta1') - dL/d(theta1) = 0 with the one-coordinate Lagrangian."""
        mass = self.mass(theta1).real
        mass_slope = _complex_step(self.mass, theta1)
        force = _complex_step(self.potential, theta1)
        return -(mass_slope * omega1**2 / 2 + force + mu * mass * omega1) / mass

    def state(self, theta1: float, omega1: float, mu: float) -> dict[str, float]:
        """The full state on the manifold and its accelerations."""
        t2, t3 = (value.real for value in self.closure(theta1))
        k2, k3 = (value.real for value in self.coefficients(theta1))
        alpha1 = self.crank_acceleration(theta1, omega1, mu)
        slope2 = _complex_step(lambda th: self.coefficients(th)[0], theta1)
        slope3 = _complex_step(lambda th: self.coefficients(th)[1], theta1)
        return {
            "theta1": theta1, "theta2": t2, "theta3": t3,
            "dot(theta1)": omega1, "dot(theta2)": k2 * omega1, "dot(theta3)": k3 * omega1,
            "ddot(theta1)": alpha1,
            "ddot(theta2)": k2 * alpha1 + slope2 * omega1**2,
            "ddot(theta3)": k3 * alpha1 + slope3 * omega1**2,
        }

    def joint_force(self, state: Mapping[str, float], mu: float) -> tuple[float, float]:
        """The force on the rocker at the coupler-rocker pin, from Newton-Euler on the rocker and the coupler.

        mu acts on every body as the force -mu m v at its centre and the torque -mu I omega: the
        equations of L0 exp(mu t) are those of L0 with these added.
        """
        t1, t2, t3 = state["theta1"], state["theta2"], state["theta3"]
        w1, w2, w3 = state["dot(theta1)"], state["dot(theta2)"], state["dot(theta3)"]
        a1, a2, a3 = state["ddot(theta1)"], state["ddot(theta2)"], state["ddot(theta3)"]
        rocker_inertia = self.m3 * self.c**2 / 3  # about its ground pivot
        coupler_inertia = self.m2 * self.b**2 / 12  # about its centre
        # rocker, moments about (d, 0): I alpha3 = c e3 x F - (c/2) m3 g cos(theta3) - mu I omega3
        rocker_row = (-self.c * math.sin(t3), self.c * math.cos(t3))
        rocker_rhs = rocker_inertia * (a3 + mu * w3) + self.c / 2 * self.m3 * self.g * math.cos(t3)
        # coupler, moments about its centre: pin forces F_B at B and -F at C, F_B from Newton's law
        vx = -self.a * w1 * math.sin(t1) - self.b / 2 * w2 * math.sin(t2)
        vy = self.a * w1 * math.cos(t1) + self.b / 2 * w2 * math.cos(t2)
        ax = -self.a * (a1 * math.sin(t1) + w1**2 * math.cos(t1)) - self.b / 2 * (a2 * math.sin(t2) + w2**2 * math.cos(t2))
        ay = self.a * (a1 * math.cos(t1) - w1**2 * math.sin(t1)) + self.b / 2 * (a2 * math.cos(t2) - w2**2 * math.sin(t2))
        push_x = self.m2 * (ax + mu * vx)
        push_y = self.m2 * (ay + mu * vy + self.g)
        cross_push = math.cos(t2) * push_y - math.sin(t2) * push_x
        coupler_row = (self.b * math.sin(t2), -self.b * math.cos(t2))  # -b e2 x F
        coupler_rhs = coupler_inertia * (a2 + mu * w2) + self.b / 2 * cross_push
        matrix = numpy.array([rocker_row, coupler_row])
        fx, fy = numpy.linalg.solve(matrix, numpy.array([rocker_rhs, coupler_rhs]))
        return float(fx), float(fy)


def _four_bar() -> FourBar:
    return FourBar(**_parameters(FOUR_BAR))


# ---------------------------------------------------------------------------------------------------
# The slider-crank's route


@dataclass(frozen=True)
class SliderCrank:
    """The driven mechanism and the pendulum on its slider."""

    r: float
    l: float
    e: float
    omega: float
    mr: float
    ms: float
    mb: float
    L: float
    g: float

    def mechanism(self, t: float) -> dict[str, float]:
        """phi, x and their first two derivatives from the loop closure, in closed form."""
        wt = self.omega * t
        phi = math.asin((self.e - self.r * math.sin(wt)) / self.l)
        phi_dot = -self.r * self.omega * math.cos(wt) / (self.l * math.cos(phi))
        phi_ddot = (self.r * self.omega**2 * math.sin(wt) + self.l * math.sin(phi) * phi_dot**2) / (self.l * math.cos(phi))
        x = self.r * math.cos(wt) + self.l * math.cos(phi)
        x_dot = -self.r * self.omega * math.sin(wt) - self.l * math.sin(phi) * phi_dot
        x_ddot = -self.r * self.omega**2 * math.cos(wt) - self.l * (math.cos(phi) * phi_dot**2 + math.sin(phi) * phi_ddot)
        return {"phi": phi, "x": x, "dot(phi)": phi_dot, "dot(x)": x_dot, "ddot(phi)": phi_ddot, "ddot(x)": x_ddot}

    def pendulum_acceleration(self, t: float, psi: float, psi_dot: float, mu: float) -> float:
        """psi'' of the pendulum on the slider: Lagrange in psi with the slider's x(t) given."""
        motion = self.mechanism(t)
        return (-(motion["ddot(x)"] * math.cos(psi) + self.g * math.sin(psi)) / self.L
                - mu * (psi_dot + motion["dot(x)"] * math.cos(psi) / self.L))

    def state(self, t: float, psi: float, psi_dot: float, mu: float) -> dict[str, float]:
        """The full state on the manifold at time t and its accelerations."""
        return self.mechanism(t) | {"psi": psi, "dot(psi)": psi_dot, "ddot(psi)": self.pendulum_acceleration(t, psi, psi_dot, mu)}

    def _bodies(self, t: float, state: Mapping[str, float]) -> list[tuple[float, float, tuple[float, float], tuple[float, float], float, float]]:
        """(mass, inertia, velocity, acceleration, spin, spin rate) of the rod, the slider and the bob."""
        wt, w = self.omega * t, self.omega
        phi, wp, ap = state["phi"], state["dot(phi)"], state["ddot(phi)"]
        psi, wq, aq = state["psi"], state["dot(psi)"], state["ddot(psi)"]
        rod_v = (-self.r * w * math.sin(wt) - self.l / 2 * wp * math.sin(phi), self.r * w * math.cos(wt) + self.l / 2 * wp * math.cos(phi))
        rod_a = (
            -self.r * w**2 * math.cos(wt) - self.l / 2 * (ap * math.sin(phi) + wp**2 * math.cos(phi)),
            -self.r * w**2 * math.sin(wt) + self.l / 2 * (ap * math.cos(phi) - wp**2 * math.sin(phi)),
        )
        slider_v, slider_a = (state["dot(x)"], 0.0), (state["ddot(x)"], 0.0)
        bob_v = (state["dot(x)"] + self.L * wq * math.cos(psi), self.L * wq * math.sin(psi))
        bob_a = (
            state["ddot(x)"] + self.L * (aq * math.cos(psi) - wq**2 * math.sin(psi)),
            self.L * (aq * math.sin(psi) + wq**2 * math.cos(psi)),
        )
        return [
            (self.mr, self.mr * self.l**2 / 12, rod_v, rod_a, wp, ap),
            (self.ms, 0.0, slider_v, slider_a, 0.0, 0.0),
            (self.mb, 0.0, bob_v, bob_a, 0.0, 0.0),
        ]

    def slider_force_x(self, t: float, state: Mapping[str, float], mu: float) -> float:
        """The rod's horizontal force on the slider: the rate of the slider's and bob's horizontal momentum.

        The file writes the rod from the crank pin, so its constraints close the loop at the slider's pin:
        f = (rod's end) - (slider), and lambda = -exp(mu t) G for the force G of the rod on the slider.
        """
        return sum(m * (acc[0] + mu * vel[0]) for m, _, vel, acc, _, _ in self._bodies(t, state)[1:])

    def torque_from_multipliers(self, t: float, state: Mapping[str, float], mu: float, multipliers: Sequence[float]) -> float:
        """The crank's torque on the pin, r x F, with F = the rod's momentum rate + its weight - the slider's push -G."""
        m, _, vel, acc, _, _ = self._bodies(t, state)[0]
        grow = math.exp(-mu * t)
        fx = m * (acc[0] + mu * vel[0]) - grow * multipliers[0]  # -G = +exp(-mu t) lambda, G the rod's force on the slider
        fy = m * (acc[1] + mu * vel[1] + self.g) - grow * multipliers[1]
        wt = self.omega * t
        return self.r * (math.cos(wt) * fy - math.sin(wt) * fx)

    def driving_torque(self, t: float, state: Mapping[str, float], mu: float) -> float:
        """torque * omega = dE/dt + mu sum (m v^2 + I w^2): the power the crank puts in."""
        power = 0.0
        for m, inertia, vel, acc, spin, spin_rate in self._bodies(t, state):
            power += m * (vel[0] * acc[0] + vel[1] * acc[1] + self.g * vel[1]) + inertia * spin * spin_rate
            power += mu * (m * (vel[0] ** 2 + vel[1] ** 2) + inertia * spin**2)
        return power / self.omega


def _slider_crank() -> SliderCrank:
    return SliderCrank(**_parameters(SLIDER_CRANK))


# ---------------------------------------------------------------------------------------------------
# holocon's side: its results evaluated at a state


def _holocon_values(derivation, state: Mapping[str, float], t: float, mu: float) -> tuple[list[float], list[float]]:
    """holocon's accelerations and lambda_k at a state given by name."""
    names = derivation.system.coordinate_names
    return derived_values(derivation, t, mu, [state[name] for name in names], [state[f"dot({name})"] for name in names])


def _derivation(path: Path, form: str):
    return derived(str(path)) if form == "auto" else derive(loaded(str(path)), explicit=False)


def _four_bar_points(seed: str) -> list[tuple[float, float, float, float]]:
    rng = random.Random(seed)
    return [(rng.uniform(-math.pi, math.pi), rng.uniform(-5.0, 5.0), rng.uniform(0.0, 3.0), mu)
            for mu in [0.0] + [rng.uniform(0.05, 0.9) for _ in range(POINTS - 1)]]


def _slider_crank_points(seed: str) -> list[tuple[float, float, float, float]]:
    rng = random.Random(seed)
    points = []
    while len(points) < POINTS:
        t = rng.uniform(0.0, 3.0)
        if abs(math.cos(4.3 * t)) < 0.2:  # the torque divides by nothing there, but keep the y check well posed
            continue
        points.append((t, rng.uniform(-1.5, 1.5), rng.uniform(-4.0, 4.0), 0.0 if not points else rng.uniform(0.05, 0.9)))
    return points


# ---------------------------------------------------------------------------------------------------
# The four-bar


def test_four_bar_route_is_consistent() -> None:
    """The route itself: the closure holds, K matches a difference quotient, the lengths are a crank-rocker."""
    linkage = _four_bar()
    lengths = sorted([linkage.a, linkage.b, linkage.c, linkage.d])
    assert lengths[0] + lengths[3] < lengths[1] + lengths[2] and linkage.a == lengths[0]  # Grashof, crank shortest
    for theta1 in numpy.linspace(-math.pi, math.pi, 13):
        t2, t3 = (value.real for value in linkage.closure(theta1))
        assert abs(linkage.a * math.cos(theta1) + linkage.b * math.cos(t2) - linkage.d - linkage.c * math.cos(t3)) < 1e-14
        assert abs(linkage.a * math.sin(theta1) + linkage.b * math.sin(t2) - linkage.c * math.sin(t3)) < 1e-14
        h = 1e-6
        ahead, behind = linkage.closure(theta1 + h), linkage.closure(theta1 - h)
        k2, k3 = linkage.coefficients(theta1)
        assert abs((ahead[0] - behind[0]).real / (2 * h) - k2.real) < 1e-8
        assert abs((ahead[1] - behind[1]).real / (2 * h) - k3.real) < 1e-8
        assert abs(math.sin(t2 - t3)) > 0.2  # the coupler never lines up with the rocker
        assert abs(linkage.force(theta1).real - _complex_step(linkage.potential, theta1)) < 1e-12


def test_four_bar_file_state_is_on_the_branch() -> None:
    """The file's initial theta2, theta3 are the closure of its theta1 on the route's branch."""
    solution = holocon.solve(FOUR_BAR, t_end=0.1, samples=2, use_cache=False)
    t2, t3 = (value.real for value in _four_bar().closure(solution.initial["theta1"]))
    assert abs(solution.initial["theta2"] - t2) < 1e-12 and abs(solution.initial["theta3"] - t3) < 1e-12
    assert not solution.warnings, solution.warnings


@pytest.mark.parametrize("form", ["auto", "mass-matrix"])
def test_four_bar_accelerations_match_the_minimal_route(form: str) -> None:
    """ddot(theta_i) at random states on the manifold equal the one-coordinate Lagrange equation's."""
    linkage, derivation = _four_bar(), _derivation(FOUR_BAR, form)
    for theta1, omega1, t, mu in _four_bar_points(f"four-bar-{form}"):
        state = linkage.state(theta1, omega1, mu)
        got, _ = _holocon_values(derivation, state, t, mu)
        for name, value in zip(("theta1", "theta2", "theta3"), got):
            want = state[f"ddot({name})"]
            assert _close(value, want), f"ddot({name}) = {value}, minimal route {want} at theta1={theta1}, mu={mu}"


@pytest.mark.parametrize("form", ["auto", "mass-matrix"])
def test_four_bar_multipliers_are_the_pin_force(form: str) -> None:
    """lambda = -exp(mu t) F, F the force on the rocker at its pin, from Newton-Euler with the minimal accelerations."""
    linkage, derivation = _four_bar(), _derivation(FOUR_BAR, form)
    for theta1, omega1, t, mu in _four_bar_points(f"four-bar-pin-{form}"):
        state = linkage.state(theta1, omega1, mu)
        _, multipliers = _holocon_values(derivation, state, t, mu)
        force = linkage.joint_force(state, mu)
        for k, (value, component) in enumerate(zip(multipliers, force)):
            want = -math.exp(mu * t) * component
            assert _close(value, want), f"lambda_{k + 1} = {value}, Newton-Euler {want} at theta1={theta1}, mu={mu}"


def test_four_bar_trajectory_matches_the_minimal_integration() -> None:
    """holocon.solve against theta1'' = F(theta1, theta1') integrated on its own, the loop closed at each sample."""
    linkage = _four_bar()
    t_end, samples = 3.0, 31
    solution = holocon.solve(FOUR_BAR, t_end=t_end, samples=samples, rtol=1e-12, atol=1e-12, use_cache=False)
    mu = solution.mu
    start = (solution.initial["theta1"], solution.initial["dot(theta1)"])
    reference = solve_ivp(lambda t, y: [y[1], linkage.crank_acceleration(y[0], y[1], mu)], (0.0, t_end), start,
                          method="DOP853", rtol=1e-13, atol=1e-13, t_eval=solution.times)
    assert reference.success
    assert max(solution.samples["theta1"]) > start[0] + 2 * math.pi  # the crank goes all the way round
    for i, t in enumerate(solution.times):
        state = linkage.state(reference.y[0][i], reference.y[1][i], mu)
        for key in ("theta1", "theta2", "theta3", "dot(theta1)", "dot(theta2)", "dot(theta3)"):
            got, want = solution.samples[key][i], state[key]
            assert _close(got, want, TRAJECTORY_TOLERANCE), f"{key}({t}) = {got}, minimal route {want}"
        for k, component in enumerate(linkage.joint_force(state, mu)):
            got, want = solution.samples[f"lambda_{k + 1}"][i], -math.exp(mu * t) * component
            assert _close(got, want, TRAJECTORY_TOLERANCE), f"lambda_{k + 1}({t}) = {got}, Newton-Euler {want}"


def test_four_bar_linearization_at_its_hanging_equilibrium() -> None:
    """The hanging equilibrium of the file's assembly is where V'(theta1) = 0, V'' > 0; M, K there are M(theta1), V''(theta1)."""
    from scipy.optimize import brentq

    linkage = _four_bar()
    start = dict(zip(("theta2", "theta3"), (value.real for value in linkage.closure(-1.5))))
    # all three given: with theta1 alone linearize takes the other assembly (lower potential), rocker pointing down
    result = holocon.linearize(FOUR_BAR, about={"theta1": -1.5, **start}, use_cache=False)
    theta1 = brentq(lambda th: linkage.force(th).real, -2.5, -0.8, xtol=1e-15)
    curvature = _complex_step(linkage.force, theta1)
    assert result.independent == ("theta1",)
    assert _close(result.equilibrium["theta1"], theta1, 1e-9)
    t2, t3 = (value.real for value in linkage.closure(theta1))
    assert _close(result.equilibrium["theta2"], t2, 1e-9) and _close(result.equilibrium["theta3"], t3, 1e-9)
    assert _close(result.mass_matrix[0][0], linkage.mass(theta1).real, 1e-9)
    assert _close(result.stiffness_matrix[0][0], curvature, 1e-7)
    assert _close(result.damping_matrix[0][0], result.mu * linkage.mass(theta1).real, 1e-9)
    assert result.verdict == "stable" and curvature > 0


# ---------------------------------------------------------------------------------------------------
# The slider-crank


def test_slider_crank_mechanism_closes_the_loop() -> None:
    """The closed-form phi(t), x(t) satisfy both constraints and their derivatives match difference quotients."""
    crank = _slider_crank()
    for t in numpy.linspace(0.0, 3.0, 11):
        m = crank.mechanism(t)
        wt = crank.omega * t
        assert abs(crank.r * math.cos(wt) + crank.l * math.cos(m["phi"]) - m["x"]) < 1e-15
        assert abs(crank.r * math.sin(wt) + crank.l * math.sin(m["phi"]) - crank.e) < 1e-15
        h = 1e-5
        ahead, behind = crank.mechanism(t + h), crank.mechanism(t - h)
        for key in ("phi", "x"):
            assert abs((ahead[key] - behind[key]) / (2 * h) - m[f"dot({key})"]) < 1e-8
            assert abs((ahead[f"dot({key})"] - behind[f"dot({key})"]) / (2 * h) - m[f"ddot({key})"]) < 1e-7


@pytest.mark.parametrize("form", ["auto", "mass-matrix"])
def test_slider_crank_accelerations_match_the_forced_motion(form: str) -> None:
    """ddot(phi), ddot(x) are the mechanism's; ddot(psi) is the shaken pendulum's."""
    crank, derivation = _slider_crank(), _derivation(SLIDER_CRANK, form)
    for t, psi, psi_dot, mu in _slider_crank_points(f"slider-crank-{form}"):
        state = crank.state(t, psi, psi_dot, mu)
        got, _ = _holocon_values(derivation, state, t, mu)
        for name, value in zip(("phi", "x", "psi"), got):
            want = state[f"ddot({name})"]
            assert _close(value, want), f"ddot({name}) = {value}, independent {want} at t={t}, mu={mu}"


@pytest.mark.parametrize("form", ["auto", "mass-matrix"])
def test_slider_crank_multipliers_give_the_driving_torque(form: str) -> None:
    """lambda_1 is the slider's momentum rate; the crank's torque they imply, times omega, is the energy rate."""
    crank, derivation = _slider_crank(), _derivation(SLIDER_CRANK, form)
    for t, psi, psi_dot, mu in _slider_crank_points(f"slider-crank-torque-{form}"):
        state = crank.state(t, psi, psi_dot, mu)
        _, (lambda1, lambda2) = _holocon_values(derivation, state, t, mu)
        gx = -math.exp(-mu * t) * lambda1
        assert _close(gx, crank.slider_force_x(t, state, mu)), f"G_x = {gx} at t={t}, mu={mu}"
        torque = crank.torque_from_multipliers(t, state, mu, (lambda1, lambda2))
        want = crank.driving_torque(t, state, mu)
        assert _close(torque, want), f"driving torque {torque} from lambda, {want} from the energy at t={t}, mu={mu}"


def test_slider_crank_trajectory_matches_the_shaken_pendulum() -> None:
    """holocon.solve against psi'' integrated on its own, with phi(t), x(t) and the driving torque from the closed form."""
    crank = _slider_crank()
    t_end, samples = 3.0, 31
    solution = holocon.solve(SLIDER_CRANK, t_end=t_end, samples=samples, rtol=1e-12, atol=1e-12, use_cache=False)
    mu = solution.mu
    start = (solution.initial["psi"], solution.initial["dot(psi)"])
    reference = solve_ivp(lambda t, y: [y[1], crank.pendulum_acceleration(t, y[0], y[1], mu)], (0.0, t_end), start,
                          method="DOP853", rtol=1e-13, atol=1e-13, t_eval=solution.times)
    assert reference.success
    for i, t in enumerate(solution.times):
        state = crank.state(t, reference.y[0][i], reference.y[1][i], mu)
        for key in ("phi", "x", "psi", "dot(phi)", "dot(x)", "dot(psi)"):
            got, want = solution.samples[key][i], state[key]
            assert _close(got, want, TRAJECTORY_TOLERANCE), f"{key}({t}) = {got}, independent {want}"
        gx = -math.exp(-mu * t) * solution.samples["lambda_1"][i]
        assert _close(gx, crank.slider_force_x(t, state, mu), TRAJECTORY_TOLERANCE)


# ---------------------------------------------------------------------------------------------------
# The other commands on both systems


def _exported(path: Path) -> dict[str, object]:
    namespace: dict[str, object] = {}
    exec(compile(holocon.export(path, "python", use_cache=False), f"<{path.stem} export>", "exec"), namespace)  # noqa: S102
    return namespace


def test_exported_python_agrees_with_the_independent_routes() -> None:
    """`holocon export --lang python`'s rhs and multipliers at states of both routes."""
    linkage, crank = _four_bar(), _slider_crank()
    cases: list[tuple[Path, Sequence[str], dict[str, float], float, float, Callable[[dict[str, float], float, float], list[float]]]] = []
    for theta1, omega1, t, mu in _four_bar_points("export-four-bar")[:2]:
        state = linkage.state(theta1, omega1, mu)
        cases.append((FOUR_BAR, ("theta1", "theta2", "theta3"), state, t, mu,
                      lambda s, t_, mu_: [-math.exp(mu_ * t_) * f for f in linkage.joint_force(s, mu_)]))
    for t, psi, psi_dot, mu in _slider_crank_points("export-slider-crank")[:2]:
        state = crank.state(t, psi, psi_dot, mu)
        cases.append((SLIDER_CRANK, ("phi", "x", "psi"), state, t, mu, None))
    modules = {path: _exported(path) for path in (FOUR_BAR, SLIDER_CRANK)}
    for path, names, state, t, mu, multipliers in cases:
        module = modules[path]
        vector = numpy.array([state[name] for name in names] + [state[f"dot({name})"] for name in names])
        derivative = module["rhs"](t, vector, mu, module["PARAMETER_VALUES"])
        for name, value in zip(names, derivative[len(names):]):
            assert _close(float(value), state[f"ddot({name})"]), f"{path.stem}: exported ddot({name})"
        got = module["multipliers"](t, vector, mu, module["PARAMETER_VALUES"])
        if multipliers is not None:
            assert all(_close(float(g), w) for g, w in zip(got, multipliers(state, t, mu)))
        else:
            assert _close(-math.exp(-mu * t) * float(got[0]), crank.slider_force_x(t, state, mu))


@pytest.mark.parametrize("path", [FOUR_BAR, SLIDER_CRANK], ids=lambda path: path.stem)
def test_animation_of_a_few_frames(path: Path, tmp_path: Path) -> None:
    """`holocon solve --animate` draws the file's draw: section."""
    gif = tmp_path / f"{path.stem}.gif"
    result = invoke("solve", str(path), "--t-end", "0.4", "--samples", "3", "--animate", str(gif), "-q")
    assert result.exit_code == 0, result.output
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    from PIL import Image

    with Image.open(gif) as image:
        assert image.n_frames >= 5


def test_slider_crank_floquet_orbit_is_stable() -> None:
    """The driven slider-crank has no rest state; the periodic orbit's multipliers lie inside the unit circle."""
    result = holocon.linearize(SLIDER_CRANK, floquet=True, use_cache=False)
    assert _close(result.period, 2 * math.pi / _slider_crank().omega, 1e-9)
    assert result.floquet_multipliers is not None and len(result.floquet_multipliers) == 2
    # with mu the two multipliers multiply to exp(-mu T) (Liouville), whatever the orbit
    product = result.floquet_multipliers[0] * result.floquet_multipliers[1]
    assert abs(product - math.exp(-result.mu * result.period)) < 1e-6
    assert result.verdict == "stable"


@pytest.mark.slow
@pytest.mark.parametrize("path", [FOUR_BAR, SLIDER_CRANK], ids=lambda path: path.stem)
def test_report_tex(path: Path, tmp_path: Path) -> None:
    """`holocon report -o x.tex` writes the LaTeX report with its plot."""
    tex = tmp_path / "x.tex"
    result = invoke("report", str(path), "-o", str(tex), "--t-end", "1", "--samples", "11", "-q")
    assert result.exit_code == 0, result.output
    text = tex.read_text()
    assert "\\begin{document}" in text and "\\end{document}" in text
    assert "lambda_{2}" in text and (tmp_path / "x-solve.png").is_file()
