"""The pictures under docs/ and the script that keeps them current: scripts/gallery.py regenerates each (all of
them: `python scripts/gallery.py`), and `python scripts/gallery.py --check`, a step of .ci/run after the tests,
regenerates them into a temporary folder and compares each with the committed one pixel by pixel. That check
takes minutes (the sweeps and the Floquet picture), so it runs once in CI rather than in the test suite."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from helpers import REPO
from PIL import Image, ImageDraw

sys.path.insert(0, str(REPO / "scripts"))
import gallery  # scripts/ is not a package: imported from its folder

DOCS = REPO / "docs"
MADE = sorted({picture.path for picture in gallery.PICTURES} | {path for paths in gallery.ALSO_WRITTEN.values() for path in paths})


def test_every_picture_under_docs_is_made_by_the_script() -> None:
    """A picture added to docs/ without a command in scripts/gallery.py would go stale unnoticed."""
    committed = sorted(str(path.relative_to(DOCS)) for path in DOCS.rglob("*") if path.suffix in (".png", ".gif"))
    assert committed == MADE


def test_every_made_picture_is_shown_by_a_page() -> None:
    pages = "".join(path.read_text(encoding="utf-8") for path in [*DOCS.rglob("*.md"), REPO / "README.md"])
    assert [path for path in MADE if path not in pages] == []


def test_the_comparison_sees_a_changed_label_and_nothing_else(tmp_path: Path) -> None:
    """pictures_differ: the same picture passes; a label-sized change, a size or a frame count fails."""
    committed = DOCS / "examples" / "wedge-sweep.png"
    same = tmp_path / "same.png"
    shutil.copyfile(committed, same)
    assert gallery.pictures_differ(committed, same) is None
    image = Image.open(committed).convert("RGB")
    ImageDraw.Draw(image).text((image.width // 2, image.height - 15), "max |lambda_1|", fill="black")  # a new axis label
    image.save(tmp_path / "label.png")
    assert "of the pixels differ" in gallery.pictures_differ(committed, tmp_path / "label.png")
    image.resize((image.width + 1, image.height)).save(tmp_path / "wider.png")
    assert "pixels, now" in gallery.pictures_differ(committed, tmp_path / "wider.png")
    assert gallery.pictures_differ(tmp_path / "absent.png", same) == "missing"
    second = image.copy()
    ImageDraw.Draw(second).rectangle((0, 0, 40, 40), fill="red")  # a frame unlike the first (Pillow merges equal ones)
    image.save(tmp_path / "two.gif", save_all=True, append_images=[second])
    assert gallery.pictures_differ(tmp_path / "two.gif", same) == "2 frames, now 1"
