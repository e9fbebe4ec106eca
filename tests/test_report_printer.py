"""The plain text report prints with one remembering printer: the same bytes as printing every expression afresh."""

from __future__ import annotations

import dataclasses

from helpers import REPO

from holocon.io.load import load_system
from holocon.render.sections import blocks
from holocon.render.text import plain_block, render_derivation
from holocon.symbolic.canonical import canonical
from holocon.symbolic.derive import derive


def test_the_report_is_the_blocks_printed_one_expression_at_a_time():
    # the Cartesian pendulum's report prints its accelerations' denominators again in the multipliers, the
    # constraint forces and the mu -> 0 limit: the printer's memo of sums and products is what is reused there
    derivation = derive(load_system(REPO / "systems" / "pendulum.yaml"))
    derivation = dataclasses.replace(derivation, canonical=canonical(derivation))
    fresh = "\n".join(plain_block(block) for block in blocks(derivation, None))
    assert render_derivation(derivation, styled=False) == fresh
    assert "Reduced system" in fresh and fresh.count("ddot(") >= 4
