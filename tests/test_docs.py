"""The documentation: every relative link resolves, and the tables of defaults match the code.

The pages are README.md, docs/*.md, benchmarks/README.md and models/README.md. A link
or image `[text](target)` with a relative target must name a file or folder that exists
(relative to the linking page), lies inside the repository and is not git-ignored; a
`#anchor` (on the same page or another .md page) must match the GitHub-style slug of a
heading there. External links (http, https, mailto) are skipped, and so is anything
inside code blocks and code spans.
"""

from __future__ import annotations

import ast
import dataclasses
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = sorted(
    [ROOT / "README.md", ROOT / "benchmarks" / "README.md", ROOT / "models" / "README.md"]
    + list((ROOT / "docs").glob("*.md"))
)
EXTERNAL = ("http://", "https://", "mailto:")

_FENCE = re.compile(r"^\s*(```|~~~)")
_CODE_SPAN = re.compile(r"(`+)(?:.+?)\1")
_LINK = re.compile(r"\]\(\s*(<[^>]*>|[^)\s]+)(?:\s+(?:\"[^\"]*\"|'[^']*'))?\s*\)")
_REFERENCE = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)")
_HEADING = re.compile(r"^\s{0,3}(#{1,6})\s+(.*?)\s*#*\s*$")


def _prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) outside fenced code blocks, with code spans blanked out."""
    out, fenced = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((number, _CODE_SPAN.sub("", line)))
    return out


def links(text: str) -> list[tuple[int, str]]:
    """Every link, image and reference-definition target: (line number, target)."""
    found = []
    for number, line in _prose_lines(text):
        targets = [m.group(1) for m in _LINK.finditer(line)]
        ref = _REFERENCE.match(line)
        if ref:
            targets.append(ref.group(1))
        found += [(number, t[1:-1] if t.startswith("<") else t) for t in targets]
    return found


def slug(heading: str) -> str:
    """GitHub's anchor for a heading's text: markup dropped, lower case, punctuation
    removed, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images -> text
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """The anchors of a page's headings; repeated headings get -1, -2, ... as on GitHub."""
    seen: dict[str, int] = {}
    out = set()
    fenced = False
    for line in text.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            continue
        m = None if fenced else _HEADING.match(line)
        if m:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def _git_ignored(path: Path, root: Path) -> bool:
    try:
        done = subprocess.run(
            ["git", "-C", str(root), "check-ignore", "-q", str(path)],
            capture_output=True,
            check=False,
        )
    except OSError:
        return False
    return done.returncode == 0


def _is_git_repo(root: Path) -> bool:
    try:
        done = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--show-toplevel"],
            capture_output=True,
            text=True,
            check=False,
        )
    except OSError:
        return False
    return done.returncode == 0 and Path(done.stdout.strip()).resolve() == root.resolve()


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """Every relative link of `page` that does not resolve, as 'page:line: target (why)'."""
    text = page.read_text(encoding="utf-8")
    check_ignored = _is_git_repo(root)
    problems = []
    for number, target in links(text):
        if target.startswith(EXTERNAL):
            continue
        where = f"{page.relative_to(root)}:{number}: {target}"
        path_part, _, anchor = target.partition("#")
        resolved = (page.parent / path_part).resolve() if path_part else page.resolve()
        if not resolved.is_relative_to(root.resolve()):
            problems.append(f"{where} (outside the repository)")
            continue
        if not resolved.exists():
            problems.append(f"{where} (no such file or folder)")
            continue
        if path_part and check_ignored and _git_ignored(resolved, root):
            problems.append(f"{where} (git-ignored: not part of the repository)")
            continue
        if anchor:
            if resolved.suffix != ".md" or not resolved.is_file():
                problems.append(f"{where} (an anchor into a file that is not Markdown)")
            elif anchor not in anchors(resolved.read_text(encoding="utf-8")):
                problems.append(f"{where} (no heading with the anchor #{anchor})")
    return problems


_OPENING_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})([^`]*)$")


def bad_fences(text: str) -> list[str]:
    """Every fence that does not close as CommonMark closes one, 'line N: why': a fence
    with text after it inside a block (a renderer reads it as code and the block runs
    on), an opening fence with a backtick in its info string, a block never closed."""
    problems, open_at, fence = [], None, ""
    for number, line in enumerate(text.splitlines(), 1):
        if open_at is None:
            m = _OPENING_FENCE.match(line)
            if m:
                open_at, fence = number, m.group(1)
            elif re.match(r"^ {0,3}```", line):
                problems.append(f"line {number}: an opening fence with a backtick after it")
            continue
        stripped = line.strip()
        if stripped.startswith(fence[0] * 3):
            run = len(stripped) - len(stripped.lstrip(fence[0]))
            if run >= len(fence) and not stripped[run:].strip():
                open_at = None
            elif run >= len(fence):
                problems.append(
                    f"line {number}: a closing fence with text after it does not close the "
                    f"block opened on line {open_at}: {line.strip()[:40]!r}"
                )
    if open_at is not None:
        problems.append(f"line {open_at}: a code block that is never closed")
    return problems


# -- the pages --------------------------------------------------------------------------
def test_fence_checker_finds_a_closing_fence_with_text_after_it():
    good = "text\n\n```bash\nls\n```\n\n~~~\ncode\n~~~\n\n````\n```\n````\n"
    assert bad_fences(good) == []
    run_on = "```bash\nls\n``` Then some prose.\nmore\n```\n"
    (problem,) = bad_fences(run_on)
    assert problem.startswith("line 3: a closing fence with text after it")
    assert bad_fences("```\ncode\n") == ["line 1: a code block that is never closed"]
    assert bad_fences("``` a `span` ```\n") == ["line 1: an opening fence with a backtick after it"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_code_fence_is_well_formed(page):
    assert bad_fences(page.read_text(encoding="utf-8")) == []


def test_pages_exist():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    assert {"README.md", "docs/rules.md", "benchmarks/README.md"} <= names


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page):
    assert broken_links(page) == []


def test_readme_links_every_docs_page():
    linked = {t.partition("#")[0] for _, t in links((ROOT / "README.md").read_text())}
    missing = [p.name for p in (ROOT / "docs").glob("*.md") if f"docs/{p.name}" not in linked]
    assert missing == []


def test_readme_is_a_front_page():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250


@pytest.mark.parametrize(
    "page",
    [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))],
    ids=lambda p: p.relative_to(ROOT).as_posix(),
)
def test_no_page_cites_a_file_the_repository_lacks(page):
    text = page.read_text().lower()
    assert "spec.md" not in text
    assert "shared/" not in text


def test_rules_page_has_the_sections_code_cites():
    headings = {
        m.group(2)
        for line in (ROOT / "docs" / "rules.md").read_text().splitlines()
        if (m := _HEADING.match(line)) and m.group(1) == "##"
    }
    wanted = {
        "World",
        "Moves",
        "One control step",
        "Sensor",
        "Rewards",
        "Observations and action masks",
        "Target choice and the rule policy",
        "Initial positions",
        "Metrics",
        "Seeds and episodes",
        "Readings where the paper is silent",
        "Knobs",
    }
    assert wanted <= headings


# -- the checker itself can fail ----------------------------------------------------------
def test_checker_reports_broken_links(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "other.md").write_text("# Other page\n\n## A section\n")
    (tmp_path / "data").mkdir()
    page = tmp_path / "docs" / "page.md"
    page.write_text(
        "# Title\n\n## Same page\n\n"
        "Good: [other](other.md), [section](other.md#a-section), [here](#same-page),\n"
        "[folder](../data/), ![img](other.md), [web](https://example.org/x.md).\n"
        "Bad: [gone](missing.md), [anchor](other.md#no-such-section), [self](#nowhere),\n"
        "[escape](../../outside.md).\n\n"
        "```\n[in code](not-checked.md)\n```\n"
        "and `[in a span](not-checked-either.md)`\n"
    )
    problems = broken_links(page, tmp_path)
    assert len(problems) == 4, problems
    assert any("missing.md (no such file" in p for p in problems)
    assert any("other.md#no-such-section (no heading" in p for p in problems)
    assert any("#nowhere (no heading" in p for p in problems)
    assert any("outside.md (outside the repository)" in p for p in problems)


def test_slugs_follow_github():
    assert slug("Does it learn?") == "does-it-learn"
    assert slug("`env_throughput.py`: steps per second") == "env_throughputpy-steps-per-second"
    assert slug("Fig. 9 at the paper's full protocol") == "fig-9-at-the-papers-full-protocol"
    assert anchors("# A\n## Verdicts\n## Verdicts\n") == {"a", "verdicts", "verdicts-1"}


# -- tables of defaults match the dataclasses ---------------------------------------------
def _table(page: Path, section: str) -> dict[str, list[str]]:
    """First column (a code span) -> the other cells, of the tables under `## section`."""
    rows, inside = {}, False
    for line in page.read_text().splitlines():
        if line.startswith("## "):
            inside = line[3:].strip() == section
            continue
        if inside and line.startswith("| `"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0].strip("`")] = cells[1:]
    return rows


def _default(field: dataclasses.Field):
    if field.default is not dataclasses.MISSING:
        return field.default
    return field.default_factory()


def _literal(cell: str):
    return ast.literal_eval(cell.strip("`"))


def test_knobs_table_matches_envconfig():
    from crs_mujoco import EnvConfig

    rows = _table(ROOT / "docs" / "rules.md", "Knobs")
    fields = {f.name: f for f in dataclasses.fields(EnvConfig)}
    assert set(rows) == set(fields)
    for name, cells in rows.items():
        assert _literal(cells[0]) == _default(fields[name]), name


def test_training_defaults_table_matches_the_dataclasses():
    from crs_mujoco.learn.config import DQNConfig
    from crs_mujoco.learn.run import RunConfig

    rows = _table(ROOT / "docs" / "training.md", "Defaults")
    dqn = {f.name: f for f in dataclasses.fields(DQNConfig)}
    run = {f.name: f for f in dataclasses.fields(RunConfig)}
    assert {f"dqn.{n}" for n in dqn} <= set(rows)
    for key, cells in rows.items():
        section, _, name = key.partition(".")
        fields = {"dqn": dqn, "run": run}[section]
        assert name in fields, key
        assert _literal(cells[0]) == _default(fields[name]), key
