"""The sympy world: kinematics, Euler-Lagrange equations, linear solves, simplification, canonical parts, closed forms."""
