"""Every markdown file the project's code and documents name exists in this repository.

A reader of the repository must be able to follow each reference: a docstring, comment, test,
README or design document that names a markdown file (``docs/safety.md``, ``README.md`` beside a
data folder, a vendor's copied spec) names one that is here. The files checked are the tracked
and not-ignored ``.py``, ``.md`` and ``.toml`` files (``git ls-files``; without git, a walk of the
tree that skips the virtual environment and build output). A name resolves when it exists, inside
the repository, relative to the repository root, to the referring file's folder, or to ``docs/``;
a bare file name (no folder, e.g. REV's ``SparkParameters-v0.1.2.md`` named in the code that
reads it) also resolves when a file of that name is in the repository. This file itself is not
checked: its job is to hold example names, good and bad.
"""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SUFFIXES = (".py", ".md", ".toml")
SKIP_DIRS = {".git", ".venv", "venv", "build", "dist", "__pycache__", ".mypy_cache",
             ".ruff_cache", ".pytest_cache", ".hypothesis"}
# A markdown file name: path characters, then the suffix, not followed by more name characters.
# "://" before it marks a URL (a page elsewhere, not a file here) and is skipped.
MD_REFERENCE = re.compile(r"(?<![A-Za-z0-9_/.:-])((?:\.\./|\./)*[A-Za-z0-9_][A-Za-z0-9_/.-]*\.md)"
                          r"(?![A-Za-z0-9_])")
URL_BEFORE = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*://\S*$")
# Names that are not references to this repository's files, each with the reason. Keep it short.
ALLOWED: dict[str, str] = {
    "firmware/swerve_can/SparkParameters-vX.md":
        "a placeholder in firmware/swerve_can/README.md's steps for a future REV release",
}


def project_files() -> list[Path]:
    """The tracked and untracked-but-not-ignored files with the checked suffixes."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            cwd=ROOT, capture_output=True, check=True, timeout=60).stdout.decode()
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.SubprocessError):
        names = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
                 if not SKIP_DIRS.intersection(p.relative_to(ROOT).parts)
                 and not any(part.endswith(".egg-info") for part in p.relative_to(ROOT).parts)]
    files = [ROOT / n for n in names if n.endswith(SUFFIXES)]
    return sorted(f for f in files if f.is_file())


def references(text: str) -> Iterator[tuple[int, str]]:
    """(line number, name) for every markdown file named in ``text`` (URLs left out)."""
    for lineno, line in enumerate(text.splitlines(), start=1):
        for m in MD_REFERENCE.finditer(line):
            if URL_BEFORE.search(line[: m.start()]):
                continue
            yield lineno, m.group(1)


def resolves(name: str, referrer: Path, names: frozenset[str] = frozenset()) -> bool:
    """``name`` exists in the repository seen from ``referrer``; ``names``: the repository's file
    names, for a bare name."""
    for base in (ROOT, referrer.parent, ROOT / "docs"):
        candidate = (base / name).resolve()
        if candidate.is_relative_to(ROOT) and candidate.is_file():
            return True
    return "/" not in name and name in names


def dangling() -> list[str]:
    bad = []
    files = project_files()
    names = frozenset(p.name for p in files)
    for path in files:
        if path == Path(__file__).resolve():
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        for lineno, name in references(text):
            if name in ALLOWED or resolves(name, path, names):
                continue
            bad.append(f"{path.relative_to(ROOT)}:{lineno}: {name}")
    return bad


def test_every_markdown_file_named_in_the_project_exists_here() -> None:
    bad = dangling()
    assert not bad, ("markdown files named but not in this repository (point the reference at "
                     "docs/, the code, or a file that exists here):\n" + "\n".join(bad))


def test_the_design_documents_exist_and_the_picture_is_referenced() -> None:
    for name in ("architecture.md", "protocols.md", "safety.md", "design.md", "layers.svg"):
        assert (ROOT / "docs" / name).is_file(), name
    assert "layers.svg" in (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")


def test_the_checker_finds_what_it_must(tmp_path: Path) -> None:
    # The checker itself: names it must see, and what it must leave alone.
    text = ("see docs/safety.md and ../shared/" "SAFETY" ".md, `README.md`, (design.md).\n"
            "https://example.org/docs/INDEX" ".md is a page elsewhere; *.md is a glob;\n"
            "SparkParameters-v0.1.2.md has digits; notes.mdx is another suffix\n")
    found = [name for _, name in references(text)]
    assert found == ["docs/safety.md", "../shared/" "SAFETY" ".md", "README.md", "design.md",
                     "SparkParameters-v0.1.2.md"]
    referrer = ROOT / "docs" / "design.md"
    assert resolves("safety.md", referrer)
    assert resolves("docs/safety.md", ROOT / "host" / "yor_host" / "nav" / "__init__.py")
    assert resolves("README.md", ROOT / "tests" / "x.py")
    assert not resolves("../shared/" "SAFETY" ".md", referrer)  # outside the repository
    assert not resolves("docs/NO_SUCH_FILE.md", referrer)
    assert resolves("SparkParameters-v0.1.2.md", referrer, frozenset({"SparkParameters-v0.1.2.md"}))
    assert not resolves("ABSENT.md", referrer, frozenset({"README.md"}))
    assert not resolves("shared/ABSENT.md", referrer, frozenset({"ABSENT.md"}))  # a folder: exact
