#!/usr/bin/env python3
"""Checks that libg3ar's includes follow the stage order.

The stages and the stages each one uses are declared once, in libg3ar/CMakeLists.txt, which
writes them to g3ar_stages.txt ("stage: used stages", lowest stage first). A file of stage S
(libg3ar/include/g3ar/S/... or libg3ar/src/S/...) may include a header of stage T only when T is
S or a stage S uses, directly or through the stages it uses. Because a stage may use only the
stages before it, the stage folders then form no cycle; the cycle check below says so again in
case the declarations themselves were edited into one.

  check_stage_order.py --stages build/cpp/g3ar_stages.txt --root libg3ar
  check_stage_order.py --self-test
"""
import argparse
import re
import sys
import tempfile
from pathlib import Path

# "g3ar/<stage>/..." (a public header) or "../<stage>/..." (a private header of another folder).
INCLUDE = re.compile(r'^\s*#\s*include\s+"(?:g3ar/(\w+)/|(?:\.\./)+(\w+)/)')


def read_stages(path):
    """{stage: [used stages]} in declaration order."""
    stages = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        name, _, used = line.partition(":")
        if not name.strip() or name.strip() in stages:
            raise ValueError(f"{path}:{number}: bad or repeated stage line '{line}'")
        stages[name.strip()] = used.split()
    return stages


def find_cycle(stages):
    """A list of stages forming a cycle of 'uses', or None."""
    state = {}
    path = []

    def visit(stage):
        state[stage] = "open"
        path.append(stage)
        for used in stages.get(stage, []):
            if state.get(used) == "open":
                return path[path.index(used):] + [used]
            if used not in state:
                cycle = visit(used)
                if cycle:
                    return cycle
        state[stage] = "done"
        path.pop()
        return None

    for stage in stages:
        if stage not in state:
            cycle = visit(stage)
            if cycle:
                return cycle
    return None


def allowed_stages(stages):
    """{stage: the stages its files may include}: itself and what it uses, transitively."""
    allowed = {}
    for stage in stages:
        reach, todo = {stage}, list(stages[stage])
        while todo:
            used = todo.pop()
            if used not in reach:
                reach.add(used)
                todo.extend(stages.get(used, []))
        allowed[stage] = reach
    return allowed


def stage_of(path, root):
    """The stage folder a file of libg3ar belongs to, or None."""
    parts = path.relative_to(root).parts
    if len(parts) >= 4 and parts[:2] == ("include", "g3ar"):
        return parts[2]
    if len(parts) >= 3 and parts[0] == "src":
        return parts[1]
    return None


def check(stages, root):
    """The problems found, one line each."""
    problems = []
    for stage, used in stages.items():
        for name in used:
            if name not in stages:
                problems.append(f"stage '{stage}' uses '{name}', which is not a declared stage")
    cycle = find_cycle(stages)
    if cycle:
        problems.append("the stages' declarations form a cycle: " + " -> ".join(cycle))
    allowed = allowed_stages(stages)
    files = sorted(p for p in root.rglob("*") if p.suffix in (".h", ".cc", ".cu", ".hpp"))
    for path in files:
        stage = stage_of(path, root)
        if stage is None:
            continue
        if stage not in stages:
            problems.append(f"{path}: folder '{stage}' is not a declared stage")
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            match = INCLUDE.match(line)
            if not match:
                continue
            target = match.group(1) or match.group(2)
            if target not in allowed[stage]:
                problems.append(f"{path}:{number}: stage '{stage}' includes stage '{target}' "
                                f"({line.strip()}), which it does not use (uses: "
                                f"{' '.join(stages[stage]) or 'nothing'})")
    return problems, len(files)


def self_test():
    """The checker on made-up trees: clean, a backwards include, a cycle."""
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        (root / "include/g3ar/low").mkdir(parents=True)
        (root / "include/g3ar/high").mkdir(parents=True)
        (root / "src/high").mkdir(parents=True)
        (root / "include/g3ar/low/a.h").write_text('#include <vector>\n#include "g3ar/low/b.h"\n')
        (root / "include/g3ar/high/c.h").write_text('#include "g3ar/low/a.h"\n')
        (root / "src/high/c.cc").write_text('#include "g3ar/high/c.h"\n#include "../low/x.h"\n')
        stages = {"low": [], "high": ["low"]}
        problems, _ = check(stages, root)
        assert problems == [], problems
        (root / "include/g3ar/low/d.h").write_text('#include "g3ar/high/c.h"\n')
        problems, _ = check(stages, root)
        assert len(problems) == 1 and "stage 'low' includes stage 'high'" in problems[0], problems
        problems, _ = check({"low": ["high"], "high": ["low"]}, root)
        assert any("cycle" in p for p in problems), problems
    print("self-test: a clean tree passes; a backwards include and a cycle are reported")
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stages", help="g3ar_stages.txt from the CMake build folder")
    parser.add_argument("--root", help="the libg3ar folder")
    parser.add_argument("--self-test", action="store_true")
    args = parser.parse_args()
    if args.self_test:
        return self_test()
    if not args.stages or not args.root:
        parser.error("--stages and --root are required")
    stages = read_stages(args.stages)
    problems, num_files = check(stages, Path(args.root).resolve())
    for problem in problems:
        print(problem)
    print(f"{num_files} files of {len(stages)} stages checked: {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
