"""Regenerate every picture under docs/ (and docs/gallery.md) from the current code: `python scripts/gallery.py`.

For each gallery system it runs holocon twice, as a user would:
`holocon derive FILE --format latex` (the equations of motion, accelerations, multipliers and the
mu -> 0 limit, typeset with pdflatex and rasterized with pdftoppm, then cropped) and
`holocon solve FILE --mu ... --plot PNG`. The other pictures (the tutorial's wedge, the sweeps, the
Floquet sweep, the report's pages, the animation) are the commands their pages show (PICTURES below).
Nothing is drawn by hand. Needs pdflatex and pdftoppm (Debian/Ubuntu: apt-get install
texlive-latex-base poppler-utils).

    python scripts/gallery.py                  # every picture, written into docs/
    python scripts/gallery.py --only wedge     # the pictures whose path contains 'wedge'
    python scripts/gallery.py --check          # regenerate into a temporary folder and compare: exit 1 if any is stale

tests/test_docs_pictures.py runs the comparison (pictures_differ) on every picture.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, ImageChops

from holocon.io.files import replacing

REPO = Path(__file__).resolve().parent.parent
DOCS = REPO / "docs"
OUTPUT = DOCS / "gallery"
PAGE = DOCS / "gallery.md"
# Two renderings of the same data on the same machine are identical; a picture is stale when more than this
# fraction of its pixels differ by more than DIFFERENT levels (a changed label moves some 0.1 % of them).
STALE_FRACTION = 2e-4
DIFFERENT = 32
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
    """Run holocon (this Python's) in the repository and return its standard output."""
    command = [sys.executable, "-m", "holocon", *arguments]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, check=False,
                            env={**os.environ, "MPLBACKEND": "Agg"})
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


def render_equations(stem: str, work: Path, output: Path = OUTPUT) -> Path:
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
    target = output / f"{stem}-equations.png"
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


def render_plot(entry: Entry, work: Path, output: Path = OUTPUT) -> Path:
    """`holocon solve --plot` for the entry's values of mu."""
    target = output / f"{entry.stem}-solve.png"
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


@dataclass(frozen=True)
class Picture:
    """One picture under docs/ and how it is made: `make(target, work)` writes it to target."""

    path: str  # relative to docs/
    make: Callable[[Path, Path], None]


def _command(*arguments: str) -> Callable[[Path, Path], None]:
    """A picture that is one holocon command; '{target}' in the arguments is replaced by the file to write."""
    def make(target: Path, work: Path) -> None:
        holocon(*(argument.replace("{target}", str(target)) for argument in arguments))
    return make


def _report_pages(pages: tuple[int, ...]) -> Callable[[Path, Path], None]:
    """The disk's report (docs/report.md's example), its pages rasterized at 90 dpi as report/disk-pageN.png."""
    def make(target: Path, work: Path) -> None:
        holocon("report", "disk", "-o", str(work / "disk.pdf"), "--quiet")
        for page in pages:
            subprocess.run(["pdftoppm", "-png", "-r", "90", "-f", str(page), "-l", str(page), "-singlefile", "disk.pdf",
                            f"disk-page{page}"], cwd=work, check=True)
            shutil.copyfile(work / f"disk-page{page}.png", target.parent / f"disk-page{page}.png")
    return make


def _gallery_equations(stem: str) -> Callable[[Path, Path], None]:
    return lambda target, work: render_equations(stem, work, target.parent)


def _gallery_plot(entry: Entry) -> Callable[[Path, Path], None]:
    return lambda target, work: render_plot(entry, work, target.parent)


PICTURES = (
    *(Picture(f"gallery/{entry.stem}-equations.png", _gallery_equations(entry.stem)) for entry in GALLERY),
    *(Picture(f"gallery/{entry.stem}-solve.png", _gallery_plot(entry)) for entry in GALLERY),
    # docs/tutorial.md
    Picture("examples/wedge-solve.png", _command("solve", "docs/examples/wedge.yaml", "--mu", "0", "--mu", "0.1", "--t-end", "4",
                                                 "--plot", "{target}", "--quiet", "--output", "/dev/null")),
    Picture("examples/wedge-sweep.png", _command("sweep", "docs/examples/wedge.yaml", "--set", "a=0:20:41", "--t-end", "2",
                                                 "--metric", "max_abs(lambda_1)", "--plot", "{target}", "-o", "/dev/null")),
    # docs/sweep.md
    Picture("sweep/spinning-hoop-omega.png", _command("sweep", "spinning-hoop", "--set", "omega=2:10:81", "--t-end", "100",
                                                      "--metric", "theta", "-o", "/dev/null", "--plot", "{target}")),
    Picture("sweep/spinning-hoop-heat.png", _command("sweep", "spinning-hoop", "--set", "omega=2:10:41", "--mu", "0.05:1:20",
                                                     "--t-end", "30", "--plot", "{target}", "--metric", "max(theta)", "-o", "/dev/null")),
    # docs/linearize.md
    Picture("linearize/kapitza.png", _command("linearize", "shaken-pendulum", "--floquet", "--about", "x=0", "--about", "y=0.55",
                                              "--mu", "0", "--sweep-param", "nu=20:200:91", "--plot", "{target}")),
    # docs/report.md: one report, two pages
    Picture("report/disk-page1.png", _report_pages((1, 4))),
    # docs/system-format.md and README.md
    Picture("animate/double-pendulum.gif", _command("solve", "double-pendulum", "--initial", "x1=1", "--initial", "y1=0",
                                                    "--initial", "x2=1", "--initial", "y2=1", "--animate", "{target}",
                                                    "--quiet", "--output", "/dev/null")),
)
ALSO_WRITTEN = {"report/disk-page1.png": ("report/disk-page4.png",)}  # pictures made by another picture's command


def regenerate(root: Path, only: str | None = None, *, verbose: bool = True) -> list[str]:
    """Make every picture (whose path contains `only`) under root, as under docs/; returns the paths written."""
    written = []
    chosen = [picture for picture in PICTURES if only is None or only in picture.path]
    with tempfile.TemporaryDirectory(prefix="holocon-pictures-") as folder:
        for number, picture in enumerate(chosen, 1):
            # progress on stderr in --check mode too: the whole run takes minutes
            print(f"[{number}/{len(chosen)}] {picture.path}", file=sys.stdout if verbose else sys.stderr, flush=True)
            target = root / picture.path
            target.parent.mkdir(parents=True, exist_ok=True)
            work = Path(folder) / picture.path.replace("/", "-")
            work.mkdir()
            picture.make(target, work)
            for path in (picture.path, *ALSO_WRITTEN.get(picture.path, ())):
                (root / path).chmod(0o644)
                written.append(path)
    return written


def _frames(path: Path) -> list:
    """The frames of a picture as RGB images (one for a PNG, every frame of a GIF)."""
    from PIL import ImageSequence

    with Image.open(path) as image:
        return [frame.convert("RGB") for frame in ImageSequence.Iterator(image)]


def pictures_differ(committed: Path, fresh: Path) -> str | None:
    """Why the committed picture is not the fresh one (size, frames, or too many pixels that differ), or None."""
    import numpy as np

    if not committed.exists():
        return "missing"
    old, new = _frames(committed), _frames(fresh)
    if len(old) != len(new):
        return f"{len(old)} frames, now {len(new)}"
    for index, (a, b) in enumerate(zip(old, new)):
        if a.size != b.size:
            return f"{a.size[0]}x{a.size[1]} pixels, now {b.size[0]}x{b.size[1]}" + (f" (frame {index})" if len(old) > 1 else "")
        changed = (np.abs(np.asarray(a, dtype=int) - np.asarray(b, dtype=int)).max(axis=2) > DIFFERENT).mean()
        if changed > STALE_FRACTION:
            return f"{changed:.2%} of the pixels differ" + (f" (frame {index})" if len(old) > 1 else "")
    return None


def stale(only: str | None = None) -> list[tuple[str, str]]:
    """The pictures under docs/ that the current code does not draw the same, with why."""
    with tempfile.TemporaryDirectory(prefix="holocon-check-") as folder:
        root = Path(folder)
        found = []
        for path in regenerate(root, only, verbose=False):
            if (why := pictures_differ(DOCS / path, root / path)) is not None:
                found.append((path, why))
        return found


def main() -> None:
    """Regenerate every picture under docs/ and write docs/gallery.md, or --check that they are current."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="only the pictures whose path under docs/ contains this")
    parser.add_argument("--check", action="store_true", help="regenerate into a temporary folder and compare; exit 1 if any is stale")
    arguments = parser.parse_args()
    missing = [tool for tool in ("pdflatex", "pdftoppm") if shutil.which(tool) is None]
    if missing:
        raise SystemExit(f"missing {', '.join(missing)}: apt-get install texlive-latex-base poppler-utils")
    if arguments.check:
        found = stale(arguments.only)
        for path, why in found:
            print(f"docs/{path} is stale: {why}")
        raise SystemExit(1 if found else 0)
    written = regenerate(DOCS, arguments.only)
    if arguments.only is None or arguments.only in "gallery":
        header = (
            "# Gallery\n\n"
            "A few of the shipped systems (`holocon list` names all of them), each derived with `holocon derive` and"
            " solved with `holocon solve --plot`. Every picture here (and under docs/) is generated by `python scripts/gallery.py`,"
            " and CI checks that they are current (`python scripts/gallery.py --check`);"
            " the equations are holocon's own LaTeX output, typeset with pdflatex. Solid lines are mu = 0, the natural"
            " Lagrangian; dashed ones are mu > 0, L = L0 exp(mu t).\n\n"
        )
        with replacing(PAGE) as temporary:
            temporary.write_text(header + "\n".join(section(entry) for entry in GALLERY), encoding="utf-8")
        print(f"wrote {PAGE.relative_to(REPO)}")
    print(f"wrote {len(written)} pictures under {DOCS.relative_to(REPO)}")


if __name__ == "__main__":
    main()
