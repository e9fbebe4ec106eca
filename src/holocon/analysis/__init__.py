"""Studies built on derive and solve: linearization, Floquet multipliers, parameter sweeps."""
