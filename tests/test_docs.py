"""Every relative link in README.md and docs/*.md resolves to a file in the repository (and its anchor to a heading)."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import pytest
from conftest import REPO

DOCUMENTS = sorted([REPO / "README.md", *(REPO / "docs").rglob("*.md")])
FENCE = re.compile(r"^(```|~~~).*?^\1", re.DOTALL | re.MULTILINE)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[(?:[^\]\n]|\][^(\n])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HTML_LINK = re.compile(r"""<(?:a|img)\b[^>]*?\b(?:href|src)\s*=\s*["']([^"']+)["']""", re.IGNORECASE)
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.MULTILINE)


def _prose(text: str) -> str:
    """The text with code blocks and inline code removed: links there are examples, not links."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def links(text: str) -> list[str]:
    """The link targets of a Markdown text: [text](target), ![alt](target), <a href>, <img src>."""
    prose = _prose(text)
    return [match.group(1) for pattern in (LINK, HTML_LINK) for match in pattern.finditer(prose)]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading anchors on its text
    text = re.sub(r"[^\w\- ]", "", text.replace("`", "").lower())
    return text.replace(" ", "-")


@cache
def anchors(path: Path) -> frozenset[str]:
    """The anchors of a Markdown file's headings (repeated headings get -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    result = set()
    for match in HEADING.finditer(FENCE.sub("", path.read_text(encoding="utf-8"))):
        base = slug(match.group(1))
        count = seen.get(base, 0)
        seen[base] = count + 1
        result.add(base if count == 0 else f"{base}-{count}")
    return frozenset(result)


def problems(document: Path, root: Path = REPO) -> list[str]:
    """What is wrong with the relative links of one document (in the tree at `root`), as readable lines."""
    root = root.resolve()
    found = []
    for target in links(document.read_text(encoding="utf-8")):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):
            continue  # https:, mailto: and the like are not files of the repository
        path_part, _, anchor = target.partition("#")
        resolved = (document.parent / path_part).resolve() if path_part else document
        if not resolved.exists():
            found.append(f"{target}: no such file")
            continue
        if root not in resolved.parents and resolved != root:
            found.append(f"{target}: outside the repository")
            continue
        if anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            found.append(f"{target}: no heading with the anchor '#{anchor}' in {resolved.relative_to(root)}")
    return found


def test_the_documents_exist():
    names = {path.relative_to(REPO).as_posix() for path in DOCUMENTS}
    assert {"README.md", "docs/system-format.md", "docs/json-output.md", "docs/tutorial.md"} <= names


@pytest.mark.parametrize("document", DOCUMENTS, ids=[path.relative_to(REPO).as_posix() for path in DOCUMENTS])
def test_relative_links_resolve(document: Path):
    assert problems(document) == []


@pytest.mark.parametrize("document", DOCUMENTS, ids=[path.relative_to(REPO).as_posix() for path in DOCUMENTS])
def test_no_reference_to_files_outside_the_repository(document: Path):
    # the original specs lived in ../shared, which users never see
    assert "../shared" not in document.read_text(encoding="utf-8")


def test_the_readme_links_the_reference_documents():
    targets = {target.partition("#")[0] for target in links((REPO / "README.md").read_text(encoding="utf-8"))}
    assert {"docs/system-format.md", "docs/json-output.md", "docs/tutorial.md", "docs/examples/disk.ipynb"} <= targets


def test_the_checker_finds_broken_links_and_anchors(tmp_path):
    (tmp_path / "other.md").write_text("# A `code` heading: with punctuation!\n\n## Twice\n\n## Twice\n")
    document = tmp_path / "doc.md"
    document.write_text(
        "[ok](other.md#a-code-heading-with-punctuation) [second](other.md#twice-1) [web](https://example.org/x)\n"
        "[missing](nowhere.md) [bad anchor](other.md#nope) ![image](pic.png) <a href=\"gone.html\">x</a>\n"
        "`[not a link](code.md)`\n\n```\n[also not](fenced.md)\n```\n"
    )
    found = problems(document, tmp_path)
    assert [line.split(":")[0] for line in found] == ["nowhere.md", "other.md#nope", "pic.png", "gone.html"]


TUTORIAL = REPO / "docs" / "tutorial.md"
WEDGE = REPO / "docs" / "examples" / "wedge.yaml"


def _fenced(text: str, language: str = "") -> list[str]:
    return [match.group(1) for match in re.finditer(rf"^```{language}\n(.*?)^```", text, re.DOTALL | re.MULTILINE)]


def test_the_tutorial_system_is_the_example_file():
    assert _fenced(TUTORIAL.read_text(encoding="utf-8"), "yaml")[0] == WEDGE.read_text(encoding="utf-8")


def test_the_tutorial_shows_what_derive_prints_now():
    from holocon.io.load import load_system
    from holocon.render.text import render_derivation
    from holocon.symbolic.derive import derive

    sections = ["constraints", "equations", "accelerations", "multipliers", "mu-zero"]
    printed = render_derivation(derive(load_system(WEDGE)), styled=False, sections=sections)
    assert printed in TUTORIAL.read_text(encoding="utf-8"), (
        "docs/tutorial.md is stale: paste the output of its section 3 command again"
    )


JSON_REFERENCE = REPO / "docs" / "json-output.md"


def _document_keys(document: object, data_names: set[str], found: set[str]) -> set[str]:
    """Every key of a JSON document, except the names of the system's own quantities (coordinates, lambda_1, ...)."""
    if isinstance(document, dict):
        for key, value in document.items():
            if key not in data_names:
                found.add(key)
            _document_keys(value, data_names, found)
    elif isinstance(document, list):
        for value in document:
            _document_keys(value, data_names, found)
    return found


def _data_names(system) -> set[str]:
    names = set(system.coordinate_names) | set(system.multiplier_names) | {p.name for p in system.parameters}
    names |= {f"dot({q})" for q in system.coordinate_names} | {f"p_{q}" for q in system.coordinate_names}
    names |= {name for name, _ in system.definitions}  # the keys of `abbreviated.definitions`
    names |= {f"f_{k + 1}" for k in range(len(system.constraints))}  # the keys of `units.constraints`
    return names | {system.time.name}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "explicit", "mu"),
    [("disk", None, 0.1), ("pendulum", None, 0.0), ("double-pendulum", False, 0.0)],
    ids=["closed-form", "numeric", "mass-matrix"],
)
def test_every_json_key_is_in_the_reference(name, explicit, mu):
    from holocon.io.cache import cached_derive
    from holocon.io.load import load_system
    from holocon.numeric.integrate import solve
    from holocon.render.json import derivation_document, solution_document

    system = load_system(name)
    derivation = cached_derive(system, use_cache=False, with_canonical=True, explicit=explicit)
    solution = solve(system, mu=mu, t_end=1.0, samples=3)
    keys = _document_keys(derivation_document(derivation), _data_names(system), set())
    keys |= _document_keys(solution_document(solution), _data_names(system), set())
    reference = JSON_REFERENCE.read_text(encoding="utf-8")
    documented = set(re.findall(r'`"?([A-Za-z_][A-Za-z0-9_]*)"?`', reference)) | set(re.findall(r'"([A-Za-z_]\w*)":', reference))
    assert sorted(keys - documented) == [], "document these keys in docs/json-output.md"


def test_every_system_file_key_is_in_the_format_reference():
    from holocon.io.load import KEYS

    table = [line for line in (REPO / "docs" / "system-format.md").read_text(encoding="utf-8").splitlines() if line.startswith("| `")]
    documented = {key for line in table for key in re.findall(r"`(\w+)`", line.split("|")[1])}
    assert sorted(set(KEYS) - documented) == []
