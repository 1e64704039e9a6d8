"""``make mutants``: mutation testing with cosmic-ray over the runtime, compress, export,
robot and evaluation packages, one set at a time (each set: modules + the test files that
test them), on a seeded sample of the mutants when a set is too big to run whole.

    python mutants/run.py SET [SET ...]    # sets: see mutants/*.toml; default: all
    python mutants/run.py --list

Per set: ``cosmic-ray init`` → skip the operator families listed in the set's config
(``[cosmic-ray.filters.operators-filter]``) → skip mutants outside the functions the set's
tests are about (``[edgeseg.functions]``: module → function names; modules not named there are
mutated whole) → keep a seeded sample of ``sample`` mutants (``[edgeseg]``; 0 = all) →
``cosmic-ray exec`` → ``cr-report``. Writes
``mutants/out/SET.sqlite`` (the session: ``cr-report``, ``cr-html``, ``cosmic-ray dump``)
and ``mutants/out/SET.txt`` (the report: every survivor with its diff). cosmic-ray mutates
the files in place and restores them: do not edit the worktree while it runs.
"""

from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).parent
OUT = HERE / "out"
BIN = Path(sys.executable).parent


def sets() -> list[str]:
    return sorted(p.stem for p in HERE.glob("*.toml"))


def function_lines(module: Path, names: list[str]) -> list[tuple[int, int]]:
    """(first, last) line of each top-level function or class method named in ``names``."""
    import ast

    tree = ast.parse(module.read_text())
    spans = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name in names:
            spans.append((node.lineno, node.end_lineno or node.lineno))
    missing = set(names) - {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef,
                                                                              ast.ClassDef))}
    if missing:
        raise SystemExit(f"mutants: expected functions {sorted(missing)} in {module}, got none")
    return spans


def skip_operators(session: Path, patterns: list[str]) -> None:
    """cr-filter-operators' rule (operator names matching a pattern are skipped), written in one
    transaction: the tool commits per mutant, minutes for a thousand on a loaded machine."""
    import re

    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    if not patterns:
        return
    rule = re.compile("|".join(f"(?:{p})" for p in patterns))
    with use_db(str(session), WorkDB.Mode.open) as db:
        skipped = [item.job_id for item in db.pending_work_items
                   if any(rule.match(m.operator_name) for m in item.mutations)]
        if skipped:
            db.set_multiple_results(skipped, WorkResult(output="Filtered operator",
                                                        worker_outcome=WorkerOutcome.SKIPPED))


def skip_outside(session: Path, functions: dict[str, list[str]]) -> None:
    """Mark mutants in the modules of ``functions`` outside those functions as skipped."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    spans = {Path(m).resolve(): function_lines(Path(m), names) for m, names in functions.items()}
    with use_db(str(session), WorkDB.Mode.open) as db:
        outside = []
        for item in db.pending_work_items:
            for mutation in item.mutations:
                module = Path(mutation.module_path).resolve()
                line = mutation.start_pos[0]
                if module in spans and not any(a <= line <= b for a, b in spans[module]):
                    outside.append(item.job_id)
                    break
        if outside:
            db.set_multiple_results(outside, WorkResult(output="outside the set's functions",
                                                        worker_outcome=WorkerOutcome.SKIPPED))


def sample(session: Path, keep: int, seed: int) -> tuple[int, int]:
    """Mark all but a seeded sample of ``keep`` pending mutants as skipped; (pending, kept)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(session), WorkDB.Mode.open) as db:
        pending = sorted(item.job_id for item in db.pending_work_items)
        if keep <= 0 or keep >= len(pending):
            return len(pending), len(pending)
        chosen = set(random.Random(seed).sample(pending, keep))
        skipped = [job for job in pending if job not in chosen]
        db.set_multiple_results(skipped, WorkResult(output="not in the seeded sample",
                                                    worker_outcome=WorkerOutcome.SKIPPED))
        return len(pending), keep


def run_set(name: str) -> None:
    config = HERE / f"{name}.toml"
    options = tomllib.loads(config.read_text()).get("edgeseg", {})
    OUT.mkdir(exist_ok=True)
    session = OUT / f"{name}.sqlite"
    session.unlink(missing_ok=True)
    subprocess.run([BIN / "cosmic-ray", "init", config, session], check=True)
    excluded = tomllib.loads(config.read_text())["cosmic-ray"]["filters"]["operators-filter"]
    skip_operators(session, excluded.get("exclude-operators", []))
    skip_outside(session, options.get("functions", {}))
    pending, kept = sample(session, int(options.get("sample", 0)), int(options.get("seed", 0)))
    print(f"mutants {name}: {pending} after the operator filter, {kept} run", flush=True)
    subprocess.run([BIN / "cosmic-ray", "exec", config, session], check=True)
    report = subprocess.run([BIN / "cr-report", "--show-output", "--surviving-only", session],
                            check=True, capture_output=True, text=True).stdout
    (OUT / f"{name}.txt").write_text(report)
    print("\n".join(report.strip().splitlines()[-4:]), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="*", help="mutant sets (mutants/SET.toml); default: all")
    parser.add_argument("--list", action="store_true", help="list the sets and exit")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(sets()))
        return 0
    unknown = [s for s in args.sets if s not in sets()]
    if unknown:
        print(f"mutants: expected sets from {sets()}, got {unknown}", file=sys.stderr)
        return 2
    for name in args.sets or sets():
        run_set(name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
