"""Regenerate docs/gallery.md and docs/gallery/*.png from the shipped systems: `python scripts/gallery.py`.

For each gallery system it runs the installed holocon twice, as a user would:
`holocon derive FILE --format latex` (the equations of motion, accelerations, multipliers and the
mu -> 0 limit, typeset with pdflatex and rasterized with pdftoppm, then cropped) and
`holocon solve FILE --mu ... --plot PNG`. Nothing is drawn by hand. Needs pdflatex and pdftoppm
(Debian/Ubuntu: apt-get install texlive-latex-base poppler-utils).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, ImageChops

REPO = Path(__file__).resolve().parent.parent
OUTPUT = REPO / "docs" / "gallery"
PAGE = REPO / "docs" / "gallery.md"
# The parts of the derivation worth a picture; the rest (parameters, momenta...) is in `holocon derive`.
SECTIONS = ("Equations of motion", "Accelerations", "Multipliers", "Limit")
RESOLUTION = 150  # dpi of the equation images
MARGIN = 16  # pixels of white kept around the cropped equations

PREAMBLE = r"""\documentclass[11pt]{article}
\usepackage[T1]{fontenc}
\usepackage{amsmath}
\usepackage[paperwidth=17cm,paperheight=40cm,margin=0.5cm]{geometry}
\pagestyle{empty}
\setlength{\parindent}{0pt}
\begin{document}
"""


@dataclass(frozen=True)
class Entry:
    """One gallery system and how it is solved."""

    stem: str
    mus: tuple[float, ...]
    t_end: float
    samples: int
    note: str  # what the picture shows


GALLERY = (
    Entry("disk", (0.0, 0.1, 0.5), 10.0, 201,
          "The paper's example. Without mu the disk accelerates uniformly; mu > 0 damps the rolling speed to the"
          " terminal value 2 g sin(alpha)/(3 R mu) while lambda_1 = -m g sin(alpha) exp(mu t)/3 grows with exp(mu t)."),
    Entry("spinning-hoop", (0.0, 0.2), 10.0, 401,
          "Two constraints, one of them time-dependent (phi = omega t). With omega^2 > g/R the bead leaves the bottom"
          " and oscillates about cos(theta) = g/(R omega^2); lambda_2 is the torque that keeps the hoop spinning."),
    Entry("varying-length", (0.0, 0.05), 30.0, 601,
          "The length is pumped near twice the natural frequency: parametric resonance. The string force lambda_1"
          " follows the pumping and the swing."),
    Entry("caldirola-kanai", (0.0, 0.3), 15.0, 301,
          "No constraints: exp(mu t) alone turns the harmonic oscillator into the damped one, ddot(x) = -mu dot(x) - k x/m."),
)


def holocon(*arguments: str) -> str:
    """Run the installed holocon in the repository and return its standard output."""
    command = [sys.executable, "-m", "holocon", *arguments]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise SystemExit(f"failed ({result.returncode}): {' '.join(command[2:])}\n{result.stderr}")
    return result.stdout


def latex_sections(fragment: str) -> str:
    """Keep the \\paragraph sections of a holocon LaTeX fragment whose titles start with SECTIONS."""
    parts = re.split(r"(?m)^(?=\\paragraph\{)", fragment)
    kept = [part for part in parts if any(part.startswith("\\paragraph{" + title) for title in SECTIONS)]
    if not kept:  # the renderer changed its headings: show everything rather than nothing
        return fragment
    return "\n".join(kept)


def render_equations(stem: str, work: Path) -> Path:
    """The derivation's equations as a cropped PNG, via pdflatex and pdftoppm."""
    body = latex_sections(holocon("derive", f"systems/{stem}.yaml", "--format", "latex"))
    tex = work / f"{stem}.tex"
    tex.write_text(PREAMBLE + body + "\n\\end{document}\n", encoding="utf-8")
    run = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", tex.name], cwd=work, capture_output=True, text=True,
        check=False,
    )
    if run.returncode != 0:
        raise SystemExit(f"pdflatex failed on the LaTeX of {stem}:\n{run.stdout[-2000:]}")
    subprocess.run(
        ["pdftoppm", "-png", "-r", str(RESOLUTION), "-f", "1", "-l", "1", "-singlefile", f"{stem}.pdf", f"{stem}-page"],
        cwd=work, check=True,
    )
    target = OUTPUT / f"{stem}-equations.png"
    crop(work / f"{stem}-page.png", target)
    return target


def crop(source: Path, target: Path) -> None:
    """Cut the white page down to the typeset content plus a margin."""
    image = Image.open(source).convert("RGB")
    box = ImageChops.difference(image, Image.new("RGB", image.size, "white")).getbbox()
    if box is None:
        raise SystemExit(f"{source} is blank")
    left, top, right, bottom = box
    image.crop((max(0, left - MARGIN), max(0, top - MARGIN), min(image.width, right + MARGIN),
                min(image.height, bottom + MARGIN))).save(target, optimize=True)


def render_plot(entry: Entry, work: Path) -> Path:
    """`holocon solve --plot` for the entry's values of mu."""
    target = OUTPUT / f"{entry.stem}-solve.png"
    mus = [argument for mu in entry.mus for argument in ("--mu", repr(mu))]
    holocon(
        "solve", f"systems/{entry.stem}.yaml", *mus, "--t-end", repr(entry.t_end), "--samples", str(entry.samples),
        "--plot", str(target), "--quiet", "--output", str(work / f"{entry.stem}-solve.txt"),
    )
    target.chmod(0o644)
    return target


def section(entry: Entry) -> str:
    """The gallery.md section of one system."""
    derivation = json.loads(holocon("derive", f"systems/{entry.stem}.yaml", "--format", "json"))
    mus = " ".join(f"--mu {mu:g}" for mu in entry.mus)
    accelerations = "\n".join(f"ddot({name}) = {value}" for name, value in derivation["accelerations"].items())
    multipliers = "\n".join(f"{name} = {value}" for name, value in derivation["multipliers"].items())
    return f"""## {derivation["title"]}

`systems/{entry.stem}.yaml` ({derivation["system"]}). {entry.note}

```
holocon derive systems/{entry.stem}.yaml
holocon solve systems/{entry.stem}.yaml {mus} --t-end {entry.t_end:g} --plot {entry.stem}.png
```

![equations of {entry.stem}](gallery/{entry.stem}-equations.png)

```
{accelerations}
{multipliers}
```

![solution of {entry.stem}](gallery/{entry.stem}-solve.png)
"""


def main() -> None:
    """Render every gallery entry and write docs/gallery.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args()
    missing = [tool for tool in ("pdflatex", "pdftoppm") if shutil.which(tool) is None]
    if missing:
        raise SystemExit(f"missing {', '.join(missing)}: apt-get install texlive-latex-base poppler-utils")
    OUTPUT.mkdir(parents=True, exist_ok=True)
    sections = []
    with tempfile.TemporaryDirectory(prefix="holocon-gallery-") as folder:
        work = Path(folder)
        for entry in GALLERY:
            print(f"{entry.stem}: equations", flush=True)
            render_equations(entry.stem, work)
            print(f"{entry.stem}: solve --plot", flush=True)
            render_plot(entry, work)
            sections.append(section(entry))
    header = (
        "# Gallery\n\n"
        "A few of the shipped systems (`holocon list` names all of them), each derived with `holocon derive` and"
        " solved with `holocon solve --plot`. Every picture here is generated by `python scripts/gallery.py`;"
        " the equations are holocon's own LaTeX output, typeset with pdflatex. Solid lines are mu = 0, the natural"
        " Lagrangian; dashed ones are mu > 0, L = L0 exp(mu t).\n\n"
    )
    PAGE.write_text(header + "\n".join(sections), encoding="utf-8")
    print(f"wrote {PAGE.relative_to(REPO)} and {len(GALLERY) * 2} images in {OUTPUT.relative_to(REPO)}")


if __name__ == "__main__":
    main()
