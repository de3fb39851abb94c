#!/usr/bin/env python3
"""Checks that every repository path the documentation cites exists.

Reads README.md, CONTRIBUTING.md and every docs/**/*.md except docs/journal/
(dated lab notes: they describe the tree as it was). Two kinds of citation
are checked:

- a markdown link or image target that is not a URL or a bare anchor, taken
  relative to the citing file's folder (as GitHub resolves it), its
  `#anchor` stripped;
- a word inside backticks (inline code, or a fenced code block) that starts
  with a top-level folder or file of the repository (`agent/`, `docs/`,
  `models/`, `README.md`, ...), with an `#anchor` or `:line` suffix
  stripped; it must exist from the repository root or from the citing
  file's folder.

Not checked: placeholders and globs (a word with `<`, `>`, `*`, `{`, `$` or
`...`, or a part after the first in capitals, as in `docs/results/FOLDER`), and what runs write rather than what the repository holds
(`target/`, `runs/`, `bench/results/`, `fuzz/artifacts/`, `.venv/`, ...),
unless a link points there.

Exit status 0 when every cited path exists; 1 otherwise, after one
`FILE:LINE: PATH` line per missing path. Python 3.11 standard library only.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Top-level names that hold run outputs, not repository content.
GENERATED_ROOTS = {"target", "runs", "data", "results", ".venv", ".venv-rllib"}
# Folders inside the repository that runs write into.
GENERATED_PREFIXES = ("bench/results/", "fuzz/artifacts/", "fuzz/corpus/", "fuzz/target/")
PLACEHOLDER = re.compile(r"[<>*{}$]|\.\.\.")
# A path part in capitals, such as FOLDER or TARGET in `docs/results/FOLDER`.
PLACEHOLDER_PART = re.compile(r"^[A-Z][A-Z0-9_-]*$")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
INLINE_CODE = re.compile(r"(`+)(.+?)\1")
FENCE = re.compile(r"^\s*(```|~~~)")
# Characters that end a path inside a code span or a command line.
WORD_SPLIT = re.compile(r"[\s,;=()\[\]'\"|]+")


def doc_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "CONTRIBUTING.md"]
    journal = ROOT / "docs" / "journal"
    for path in sorted((ROOT / "docs").rglob("*.md")):
        if journal not in path.parents:
            files.append(path)
    return [f for f in files if f.is_file()]


def top_level_names() -> set[str]:
    return {
        p.name
        for p in ROOT.iterdir()
        if not p.name.startswith(".") and p.name not in GENERATED_ROOTS
    }


def is_url(target: str) -> bool:
    return bool(re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target)) or target.startswith("//")


def link_problem(doc: Path, target: str) -> str | None:
    """The path a link target names, when it does not exist."""
    if is_url(target) or target.startswith("#") or PLACEHOLDER.search(target):
        return None
    path = target.split("#", 1)[0].split("?", 1)[0]
    if not path:
        return None
    resolved = (doc.parent / path).resolve()
    if resolved.exists():
        return None
    try:
        return str(resolved.relative_to(ROOT))
    except ValueError:
        return target


def code_word_problem(word: str, tops: set[str], here: Path) -> str | None:
    """The repository path a word in backticks cites, when it exists neither
    from the repository root nor from the citing file's folder `here`."""
    word = word.strip(".,;:!?")
    word = word.removeprefix("./")
    if not word or PLACEHOLDER.search(word) or is_url(word):
        return None
    word = word.split("#", 1)[0]
    word = re.sub(r":\d+(?:-\d+)?$", "", word)
    head = word.split("/", 1)[0]
    if head not in tops:
        return None
    if any(PLACEHOLDER_PART.match(part) for part in word.split("/")[1:]):
        return None
    if "/" not in word and not (ROOT / head).is_file():
        # a bare folder name (`docs`, `train`) is a word, not a citation
        return None
    if any(word.startswith(p) for p in GENERATED_PREFIXES):
        return None
    return None if (ROOT / word).exists() or (here / word).exists() else word


def check(doc: Path, tops: set[str]) -> list[str]:
    problems = []
    rel = doc.relative_to(ROOT)
    in_fence = False
    for number, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        found: list[str | None] = []
        if in_fence:
            found += [code_word_problem(w, tops, doc.parent) for w in WORD_SPLIT.split(line)]
        else:
            found += [link_problem(doc, m.group(1)) for m in LINK.finditer(line)]
            for m in INLINE_CODE.finditer(line):
                found += [code_word_problem(w, tops, doc.parent) for w in WORD_SPLIT.split(m.group(2))]
        for path in found:
            if path is not None:
                problems.append(f"{rel}:{number}: {path}")
    return problems


def main() -> int:
    tops = top_level_names()
    files = doc_files()
    problems = [p for doc in files for p in check(doc, tops)]
    for p in problems:
        print(p)
    if problems:
        print(f"{len(problems)} cited path(s) missing, in {len(files)} documents", file=sys.stderr)
        return 1
    print(f"every cited repository path exists ({len(files)} documents)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
