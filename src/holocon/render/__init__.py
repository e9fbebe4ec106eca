"""Renderers: pure functions from a Derivation or Solution to text, LaTeX or JSON."""
