"""The repository explains itself: no tracked file points outside it, and every docs/ link resolves.

A newcomer who clones synbench has only the repository. So no git-tracked text file may point at
the project's shared folder or at the documents that used to live there (the science, the design
and the anchor facts now live in docs/), nor at an absolute path of one machine. And every
relative markdown link in a tracked .md file, and every ``docs/<page>.md`` a file names, must
exist in the tree.

Plain Python and git only (no synbench import), so it runs before ``make install``.
"""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SELF = Path(__file__).resolve().relative_to(REPO).as_posix()

#: pointers out of the repository: (pattern, what it is). The names are spelled in pieces so that
#: this file itself holds no pointer (a reader grepping the tree for them finds nothing here).
_SHARED, _SPEC, _DESIGN, _REFS = "sha" "red", "SP" "EC", "DES" "IGN", "REFER" "ENCES"
OUTSIDE = [
    (re.compile(r"\.\./" + _SHARED), "the project's shared folder"),
    (re.compile(_SHARED + f"/({_SPEC}|{_DESIGN}|{_REFS})"), "a document of the shared folder"),
    (re.compile(rf"\b{_SPEC} ?§"), "a section of the old science spec (now docs/science.md §n)"),
    (re.compile(rf"\b{_SPEC}\.md\b"), "the old science spec (now docs/science.md)"),
    (re.compile(rf"\b{_DESIGN}\.md\b"), "the old design document (now docs/design.md)"),
    (re.compile(rf"\b{_REFS}\.md\b"), "the old reference facts (now docs/references.md)"),
    (re.compile(r"(?<![\w.])/wo" r"rk/"), "an absolute path on one machine"),
]

LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
DOCS_NAME = re.compile(r"(?<![\w/.-])docs/[\w./-]*\.md\b")


def tracked_text_files() -> list[tuple[str, str]]:
    """(path, text) of every git-tracked file that is text (no NUL byte in its first 8 KiB)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:  # not a git checkout (e.g. an sdist)
        pytest.skip(f"git ls-files unavailable: {e}")
    files = []
    for name in out.decode().split("\0"):
        p = REPO / name
        if not name or name == SELF or not p.is_file():
            continue
        raw = p.read_bytes()
        if b"\0" in raw[:8192]:
            continue
        files.append((name, raw.decode("utf-8", errors="replace")))
    return files


def outside_pointers(files) -> list[str]:
    hits = []
    for name, text in files:
        for n, line in enumerate(text.splitlines(), 1):
            for pat, what in OUTSIDE:
                if pat.search(line):
                    hits.append(f"{name}:{n}: {what}: {line.strip()[:120]}")
    return hits


def _missing(target: str) -> bool:
    return not (REPO / target).exists()


def broken_links(files) -> list[str]:
    bad = []
    for name, text in files:
        if name.endswith(".md"):
            for m in LINK.finditer(text):
                target = m.group(1).split("#", 1)[0]
                if not target or re.match(r"^[a-z][a-z0-9+.-]*:", target):   # anchor only, or a URL
                    continue
                if target.startswith("/"):
                    bad.append(f"{name}: link to an absolute path {target}")
                    continue
                resolved = (REPO / name).parent.joinpath(target).resolve()
                try:
                    rel = resolved.relative_to(REPO).as_posix()
                except ValueError:
                    bad.append(f"{name}: link {target} leaves the repository")
                    continue
                if _missing(rel):
                    bad.append(f"{name}: link {target} -> {rel} does not exist")
        for m in DOCS_NAME.finditer(text):
            if _missing(m.group(0)):
                bad.append(f"{name}: names {m.group(0)}, which does not exist")
    return sorted(set(bad))


def test_no_tracked_file_points_outside_the_repository():
    hits = outside_pointers(tracked_text_files())
    assert not hits, f"{len(hits)} pointer(s) outside the repository:\n" + "\n".join(hits)


def test_docs_links_resolve():
    bad = broken_links(tracked_text_files())
    assert not bad, f"{len(bad)} broken link(s):\n" + "\n".join(bad)


def test_the_checks_can_fail():
    """The detectors catch what they are meant to (so a green run means something)."""
    line = (f"# see {_SPEC} §4 and ../{_SHARED}/{_SPEC}.md, {_DESIGN}.md, {_REFS}.md, /" "work/wt/x\n")
    probe = [("x.py", line),
             ("docs/x.md", "[a](nope.md) [b](../README.md) [c](https://example.org) docs/nowhere.md\n")]
    assert len(outside_pointers(probe)) == 7
    bad = broken_links(probe)
    assert any("nope.md" in b for b in bad) and any("docs/nowhere.md" in b for b in bad)
    assert not any("README.md" in b or "example.org" in b for b in bad)
