"""The plain text's notes: aligned after short rows, right after a long one, and never trailing spaces (issue 27)."""

from __future__ import annotations

import re

import sympy
from conftest import SYSTEMS_DIR

from holocon.io.cache import cached_derive
from holocon.io.load import load_system
from holocon.render.sections import Block, Relation
from holocon.render.text import NOTE_COLUMN, plain_block, render_derivation


def test_one_long_row_does_not_push_the_other_notes_out() -> None:
    x, y = sympy.symbols("x y")
    long = sum(sympy.Symbol(f"a{i}") * x**i for i in range(40))  # a row of some 300 columns
    block = Block("energy", "Energy", (Relation(sympy.Symbol("E"), x + y, note="T + V"), Relation(sympy.Symbol("P"), long, note="power"),
                                       Relation(sympy.Symbol("Q"), sympy.Integer(0), note="forces")))
    title, rule, short, wide, zero = plain_block(block).rstrip("\n").split("\n")
    assert (title, rule) == ("Energy", "------")
    assert short == "  E = x + y    (T + V)"  # the short rows align with each other only
    assert zero == "  Q = 0        (forces)"
    assert re.search(r"\S    \(power\)$", wide)  # four spaces after the long body, not padding before the short ones
    assert len(wide) > 250 and "     " not in wide


def test_the_energy_balance_of_a_shipped_system_has_no_padding() -> None:
    """spinning-hoop's energy balance has rows of 200 columns: the short rows' notes stay within NOTE_COLUMN + 4."""
    system = load_system(SYSTEMS_DIR / "spinning-hoop.yaml")
    printed = render_derivation(cached_derive(system, use_cache=False, with_canonical=True), styled=False)
    lines = printed.splitlines()
    assert not [line for line in lines if line != line.rstrip()]  # no trailing spaces anywhere
    start = lines.index(next(line for line in lines if line.startswith("Energy balance")))
    rows = [line for line in lines[start + 2 :] if line.startswith("  ")]
    assert len(rows) >= 6
    for row in rows:
        body, gap, _ = re.match(r"(.*?\S)( +)(\(.*\))$", row).groups()
        assert len(gap) == 4 or len(body) + len(gap) <= NOTE_COLUMN + 4, row  # aligned, or right after a long body
