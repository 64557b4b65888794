"""The project speaks of itself: no text a user reads — code, tests, docs, notebooks, benchmark
scripts and their output — talks about how the work on it was organised (rounds of work, issue
numbers of a tracker), and none cites files outside the project.

pytest's own vocabulary (``scope="session"``, ``session_start``) is not such talk and passes.
"""

import os
import re
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("gaitjax", "tests", "docs", "notebooks", "benchmarks")
SUFFIXES = {".py", ".md", ".toml", ".ipynb", ".txt", ".cfg", ".in"}

#: Phrases about the work rather than the project. Each is a regular expression, matched
#: case-insensitively.
PROCESS = [
    r"\bissues?\s*(no\.?\s*)?#?\d+",  # "issue 13", "issues 14", "issue #7"
    r"\bthe issue('s)?\b",
    r"\b(this|that|previous|last|earlier|prior|next|later|each|every|one|another)\s+sessions?\b",
    r"\bsession's\b",
    r"\b(earlier|previous|last|later|next|this|one)\s+rounds?\s+of\s+work\b",
]
#: Paths a user of the installed project does not have (case-sensitive: the project's own
#: `docs/method.md` is cited everywhere).
OUTSIDE = [r"\.\./shared", r"\bMETHOD\.md\b", r"\bSTYLE\.md\b"]


def project_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "pyproject.toml"]
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix in SUFFIXES and path.is_file() and "__pycache__" not in path.parts:
                files.append(path)
    return [p for p in files if p.exists() and p != Path(__file__).resolve()]


def offending_lines(patterns: list[str], flags: int = re.IGNORECASE) -> list[str]:
    regex = re.compile("|".join(f"(?:{p})" for p in patterns), flags)
    hits = []
    for path in project_files():
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if regex.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:120]}")
    return hits


def test_the_files_are_found():
    names = {p.relative_to(ROOT).as_posix() for p in project_files()}
    assert {"README.md", "docs/method.md", "gaitjax/programs.py", "tests/conftest.py"} <= names


@pytest.mark.parametrize(
    "line",
    [
        "as issue 13 asked",
        "Issues 14 and 15",
        "the issue's numbers",
        "unlike the previous session",
        "this session's change",
        "in an earlier round of work",
    ],
)
def test_the_phrases_are_recognised(line):
    regex = re.compile("|".join(f"(?:{p})" for p in PROCESS), re.IGNORECASE)
    assert regex.search(line)


@pytest.mark.parametrize(
    "line",
    [
        '@pytest.fixture(scope="session")',
        "def pytest_sessionstart(session):",
        "solver issues a warning",
        "result.issues",
    ],
)
def test_the_project_vocabulary_passes(line):
    regex = re.compile("|".join(f"(?:{p})" for p in PROCESS), re.IGNORECASE)
    assert not regex.search(line)


def test_no_talk_of_how_the_work_was_organised():
    hits = offending_lines(PROCESS)
    assert not hits, "say what is true of the project now instead:\n" + "\n".join(hits)


def test_no_files_outside_the_project_are_cited():
    hits = offending_lines(OUTSIDE, flags=0)
    assert not hits, "cite the project's own docs instead:\n" + "\n".join(hits)


def test_the_readme_links_travel_with_the_source_distribution(tmp_path):
    """Every file the README links to (``[…](docs/method.md#…)``, ``![…](docs/…png)``) is in the
    source distribution that setuptools builds from the project's own files."""
    setuptools = pytest.importorskip("setuptools")
    if int(setuptools.__version__.split(".")[0]) < 77:
        pytest.skip("the project's pyproject.toml needs setuptools ≥ 77 (the test extra has it)")
    from setuptools import build_meta

    links = set(re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", (ROOT / "README.md").read_text(encoding="utf-8")))
    local = {link for link in links if "://" not in link}
    assert {"docs/method.md"} <= local
    assert all((ROOT / link).is_file() for link in local), sorted(link for link in local if not (ROOT / link).is_file())
    cwd = Path.cwd()
    try:
        os.chdir(ROOT)  # build_meta builds the project in the working directory
        name = build_meta.build_sdist(str(tmp_path))
    finally:
        os.chdir(cwd)
    with tarfile.open(tmp_path / name) as sdist:
        members = {m.split("/", 1)[1] for m in sdist.getnames() if "/" in m}
    assert local <= members, sorted(local - members)


def heading_anchors(path: Path) -> set[str]:
    """The anchors GitHub gives a Markdown file's headings: lower case, punctuation dropped
    (letters of any script, digits, ``-`` and ``_`` kept), spaces to hyphens."""
    anchors, fenced = set(), False
    for line in path.read_text(encoding="utf-8").splitlines():
        fenced ^= line.startswith("```")
        if not fenced and line.startswith("#"):
            text = line.lstrip("#").strip().lower()
            anchors.add("".join(c for c in text if c.isalnum() or c in " -_").replace(" ", "-"))
    return anchors


@pytest.mark.parametrize("page", ["README.md", "docs/guide.md", "docs/validation.md"])
def test_every_link_and_anchor_of_the_guides_resolves(page):
    source = ROOT / page
    for target, anchor in re.findall(r"\]\(([^)#\s]*)(?:#([^)\s]*))?\)", source.read_text(encoding="utf-8")):
        if "://" in target:
            continue
        path = (source.parent / target).resolve() if target else source
        assert path.is_file(), f"{page}: no file {target}"
        if anchor:
            assert anchor in heading_anchors(path), f"{page}: no heading #{anchor} in {target or page}"
