#!/usr/bin/env python3
"""Module imports inside each crate of the workspace, and any import circle.

Prints, per crate, which of its modules each module uses (`crate::a::...`,
`super::...` from a child, or a re-exported name of the crate root), as
`module -> used, used`. Exits 1 when some crate's modules import each other
in a circle, naming it. Run by scripts/test.sh; CONTRIBUTING.md shows the
output.

Rules, kept simple on purpose:
- a module is a file under src/ (`a/mod.rs` and `a.rs` are `a`; `a/b.rs` is
  `a::b`, counted as `a` for edges between top-level modules);
- `pub use` and `mod` lines are declarations, not uses; other `use` lines
  and paths in code are uses;
- `#[cfg(test)]` modules at the end of a file are skipped (tests may use
  anything);
- `crate::Name` for a name the crate root re-exports (`pub use m::Name`)
  counts as a use of `m`; for a name defined in the root itself, of the root.
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CRATES = ["common", "proto", "server", "sim", "agent", "launcher", "faults", "tests", "train/lcx_env"]


def strip(text: str) -> str:
    """Code without comments, strings and trailing #[cfg(test)] modules."""
    cut = re.search(r"^#\[cfg\(test\)\]\s*\n\s*(?:pub(?:\(\w+\))? )?mod \w+\s*[{;]", text, re.M)
    if cut:
        text = text[: cut.start()]
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r'"(?:\\.|[^"\\])*"', '""', text)
    return text


def module_of(src: Path, path: Path) -> str:
    rel = path.relative_to(src).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "mod":
        parts = parts[:-1]
    if parts in (["lib"], ["main"]):
        return "(root)" if parts == ["lib"] else "(main)"
    return parts[0]  # edges between top-level modules


def reexports(lib: str) -> dict[str, str]:
    names: dict[str, str] = {}
    for m in re.finditer(r"^pub use (\w+)::(?:\{([^}]*)\}|(\w+))\s*;", lib, re.M | re.S):
        module, group, single = m.group(1), m.group(2), m.group(3)
        for name in ([single] if single else re.split(r"[,\s]+", group)):
            name = name.split(" as ")[-1].strip()
            if name and name != "self":
                names[name] = module
    return names


def graph(crate: Path) -> dict[str, set[str]]:
    src = crate / "src"
    files = sorted(p for p in src.rglob("*.rs"))
    lib_path = src / "lib.rs"
    lib = strip(lib_path.read_text()) if lib_path.exists() else ""
    names = reexports(lib)
    modules = {module_of(src, p) for p in files}
    edges: dict[str, set[str]] = {m: set() for m in modules}
    for path in files:
        me = module_of(src, path)
        code = strip(path.read_text())
        code = re.sub(r"^\s*pub(\([^)]*\))? use [^;]*;", "", code, flags=re.M)
        code = re.sub(r"^\s*(#\[[^\]]*\]\s*)*(pub(\([^)]*\))? )?mod \w+;", "", code, flags=re.M)
        if me == "(root)":
            # the root names its modules and re-exported items without `crate::`
            for m in re.finditer(r"(?<![:\w])(\w+)(::|\b)", code):
                word, sep = m.group(1), m.group(2)
                if sep == "::" and word in modules and word != me:
                    edges[me].add(word)
                elif word in names and names[word] != me:
                    edges[me].add(names[word])
        for m in re.finditer(r"\bcrate::(\w+)", code):
            target = m.group(1)
            if target in modules:
                used = target
            elif target in names:
                used = names[target]
            else:
                used = "(root)"
            if used != me:
                edges[me].add(used)
        for m in re.finditer(r"\bsuper::(\w+)", code):
            if path.parent == src and me not in ("(root)", "(main)"):
                target = m.group(1)
                used = target if target in modules else names.get(target, "(root)")
                if used != me:
                    edges[me].add(used)
    if "(main)" in edges and lib_path.exists():
        edges["(main)"].discard("(root)")
    return edges


def cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(edges):
        if n not in state and (found := visit(n)):
            return found
    return None


def main() -> int:
    failed = False
    for name in CRATES:
        crate = ROOT / name
        if not (crate / "src").exists():
            continue
        edges = graph(crate)
        print(f"{name}/")
        for module in sorted(edges):
            used = ", ".join(sorted(edges[module])) or "-"
            print(f"  {module} -> {used}")
        if (found := cycle(edges)):
            print(f"  IMPORT CIRCLE: {' -> '.join(found)}")
            failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
