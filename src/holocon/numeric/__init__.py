"""The sympy-free numeric world: generated numpy code, integration, initial states, ensembles. No module here imports sympy at module level."""
