"""Regenerate the golden renderer outputs in tests/golden/ for every systems/*.yaml: `python tests/update_golden.py`."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from helpers import REPO, SYSTEMS_DIR

from holocon.errors import HoloconError
from holocon.io.load import load_system
from holocon.model import Derivation
from holocon.render import latex, text
from holocon.symbolic.derive import derive

GOLDEN_DIR = REPO / "tests" / "golden"
UPDATE_HINT = "run python tests/update_golden.py"


def portable(derivation: Derivation, path: Path) -> Derivation:
    """The derivation with its source written as systems/<file>, so goldens do not depend on the checkout's place."""
    system = dataclasses.replace(derivation.system, source=f"systems/{path.name}")
    return dataclasses.replace(derivation, system=system)


def golden_outputs(derivation: Derivation, path: Path) -> dict[str, str]:
    """Golden file name -> expected content, for one system file."""
    fixed = portable(derivation, path)
    return {
        f"{path.stem}.txt": text.render_derivation(fixed, styled=False),
        f"{path.stem}.tex": latex.render_derivation(fixed),
    }


# Two shipped files as they were before units existed, with their goldens beside them: a file without units
# must print without any (tests/test_render_units.py).
UNITS_FREE_DIR = REPO / "tests" / "units_free"


def main() -> int:
    """Write every golden file (and say which changed)."""
    GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    failed = 0
    for folder, goldens in ((SYSTEMS_DIR, GOLDEN_DIR), (UNITS_FREE_DIR, UNITS_FREE_DIR)):
        for path in sorted(folder.glob("*.yaml")):
            try:
                outputs = golden_outputs(derive(load_system(path)), path)
            except HoloconError as error:
                print(f"FAILED {path.relative_to(REPO)}: {error}", file=sys.stderr)
                failed += 1
                continue
            for name, content in outputs.items():
                target = goldens / name
                old = target.read_text(encoding="utf-8") if target.exists() else None
                if old != content:
                    target.write_text(content, encoding="utf-8")
                    print(("updated " if old is not None else "created ") + str(target.relative_to(REPO)))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
