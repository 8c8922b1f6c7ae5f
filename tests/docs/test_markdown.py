"""The project's markdown renders as written: every table's rows have its header's column count, no heading or
table is folded into a paragraph, and every relative link reaches a file (and a heading, when it names one).

A reflow that merged lines once folded a heading and its whole table into one paragraph of bench/README.md,
and nothing noticed; these checks read the files as GitHub's renderer would, without rendering them.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *(ROOT / "bench").glob("*.md")])
SEPARATOR = re.compile(r"^\s*\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
CODE_SPAN = re.compile(r"`[^`]*`")
FOLDED = re.compile(r"\S\s+#{2,6} \S|\|\s*:?-{3,}:?\s*\|")  # a heading or a separator after other text


def prose_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of the lines outside fenced code blocks."""
    lines, fenced = [], False
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced:
            lines.append((number, line))
    return lines


def cells(row: str) -> int:
    """Columns of a table row: cells between unescaped pipes, code spans (which may hold pipes) masked."""
    text = CODE_SPAN.sub("x", row).replace("\\|", "x").strip()
    return len(text.removeprefix("|").removesuffix("|").split("|"))


def table_errors(path: Path, root: Path = ROOT) -> list[str]:
    """Rows (and separators) whose column count is not their header's: GitHub drops or pads their cells."""
    lines = prose_lines(path)
    errors = []
    for at, (number, line) in enumerate(lines[1:], 1):
        if not SEPARATOR.match(line) or "|" not in line:
            continue
        header_number, header = lines[at - 1]
        width, separator = cells(header), cells(line)
        if separator != width:
            errors.append(f"{path.relative_to(root)}:{number}: separator has {separator} columns, header {width}")
        for row_number, row in lines[at + 1:]:
            if "|" not in row or not row.strip():
                break
            if cells(row) != width:
                errors.append(f"{path.relative_to(root)}:{row_number}: row has {cells(row)} columns, "
                              f"the header at line {header_number} {width}")
    return errors


def folded_errors(path: Path, root: Path = ROOT) -> list[str]:
    """Lines where a heading or a table separator sits inside prose: a reflow merged them into a paragraph."""
    return [f"{path.relative_to(root)}:{number}: a heading or table row inside a paragraph"
            for number, line in prose_lines(path)
            if not line.lstrip().startswith("|") and FOLDED.search(CODE_SPAN.sub("x", line))]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped but hyphens, spaces to hyphens."""
    text = CODE_SPAN.sub(lambda m: m.group(0)[1:-1], heading.strip().lstrip("#").strip()).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


@functools.cache
def anchors(path: Path) -> frozenset[str]:
    """Every heading's anchor; a repeated heading's later copies get -1, -2, ... as on GitHub (read once per
    file, however many links name it)."""
    names: set[str] = set()
    counts: dict[str, int] = {}
    for _, line in prose_lines(path):
        if re.match(r"^#{1,6} ", line):
            base = slug(line)
            names.add(f"{base}-{counts[base]}" if base in counts else base)
            counts[base] = counts.get(base, 0) + 1
    return frozenset(names)


def link_errors(path: Path, root: Path = ROOT) -> list[str]:
    """Relative links (outside code) to a file that is not there, or to a heading the file lacks."""
    errors = []
    for number, line in prose_lines(path):
        for target in LINK.findall(CODE_SPAN.sub("", line)):
            if re.match(r"^[a-z]+:", target):  # http(s), mailto: not ours to check
                continue
            file_part, _, anchor = target.partition("#")
            file = (path.parent / file_part).resolve() if file_part else path
            where = f"{path.relative_to(root)}:{number}: link {target!r}"
            if not file.exists():
                errors.append(f"{where}: no such file")
            elif anchor and file.suffix == ".md" and anchor not in anchors(file):
                errors.append(f"{where}: no heading with that anchor in {file.relative_to(root)}")
    return errors


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_tables_have_their_headers_column_count(path: Path) -> None:
    assert table_errors(path) == []


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_heading_or_table_is_folded_into_a_paragraph(path: Path) -> None:
    assert folded_errors(path) == []


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_reach_their_files_and_headings(path: Path) -> None:
    assert link_errors(path) == []


def test_the_checks_catch_a_folded_table_and_a_broken_link(tmp_path: Path) -> None:
    """The checks themselves: a row short of a column, a heading and a table folded into prose, a missing file
    and a missing heading are all named."""
    (tmp_path / "other.md").write_text("# A heading\n")
    page = tmp_path / "page.md"
    page.write_text("| a | b |\n| --- | --- |\n| 1 | 2 |\n| 3 |\n\n```\n| not | a | table |\n| --- |\n```\n"
                    "[x](other.md#a-heading) [y](missing.md) [z](other.md#nowhere) `[code](missing.md)`\n"
                    "as measured.  ### Tables 2-5\nthe rows  | row | HOTA | | --- | --- |\n")
    assert table_errors(page, tmp_path) == ["page.md:4: row has 1 columns, the header at line 1 2"]
    assert folded_errors(page, tmp_path) == ["page.md:11: a heading or table row inside a paragraph",
                                             "page.md:12: a heading or table row inside a paragraph"]
    assert link_errors(page, tmp_path) == ["page.md:10: link 'missing.md': no such file",
                                           "page.md:10: link 'other.md#nowhere': no heading with that anchor in other.md"]
