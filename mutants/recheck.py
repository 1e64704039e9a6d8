"""Re-run the surviving mutants of earlier ``mutants/run.py`` sessions against today's tests.

    python mutants/recheck.py SET [SET ...]     # reads mutants/out/SET.sqlite

After tests were added for the survivors of a run, this applies each survivor's recorded diff
again (``patch``, so lines that moved still match; a diff whose lines changed no longer
applies and is reported as such), runs the set's test command, and restores the module. Each
survivor ends up as one of:

- KILLED: a test now fails under the mutant (the first failing test is named);
- EQUIVALENT: listed in ``mutants/equivalent/SET.toml`` with the reason no test can tell it
  apart (``[[equivalent]]`` tables: module, before, after, reason);
- SURVIVED: still uncaught — a missing test;
- GONE: the mutated line no longer exists in the code (the code changed since the run).

Writes ``mutants/out/SET.recheck.txt`` and prints the counts. Like ``run.py`` it edits files in
place: nothing else may run in this worktree meanwhile.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).parent
OUT = HERE / "out"
ROOT = HERE.parent


@dataclass(frozen=True)
class Survivor:
    """One surviving mutant: its module, the line before and after, and the recorded diff."""

    job_id: str
    module: str
    line: int
    operator: str
    before: str
    after: str
    diff: str

    @property
    def key(self) -> str:
        """How ``equivalent.toml`` names it: module, then the line before → after."""
        return f"{self.module}: {self.before} → {self.after}"


def survivors(session: Path) -> list[Survivor]:
    """The survivors recorded in a cosmic-ray session, in job order."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    found = []
    with use_db(str(session), WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if (result.worker_outcome != WorkerOutcome.NORMAL
                    or result.test_outcome != TestOutcome.SURVIVED):
                continue
            mutation = item.mutations[0]
            body = (result.diff or "").split("\n", 1)[1]  # after "--- mutation diff ---"
            minus = [ln[1:].strip() for ln in body.splitlines()
                     if ln.startswith("-") and not ln.startswith("---")]
            plus = [ln[1:].strip() for ln in body.splitlines()
                    if ln.startswith("+") and not ln.startswith("+++")]
            found.append(Survivor(item.job_id, str(mutation.module_path), mutation.start_pos[0],
                                  mutation.operator_name, " / ".join(minus), " / ".join(plus),
                                  body + "\n"))
    return found


def equivalents(name: str) -> dict[str, str]:
    """``key → reason`` of set ``name``'s mutants judged equivalent (``[[equivalent]]`` tables
    of ``mutants/equivalent/NAME.toml``; before/after: the stripped lines of the diff)."""
    path = HERE / "equivalent" / f"{name}.toml"
    if not path.is_file():
        return {}
    entries = tomllib.loads(path.read_text()).get("equivalent", [])
    table = {}
    for entry in entries:
        missing = {"module", "before", "after", "reason"} - set(entry)
        if missing:
            raise SystemExit(f"{path}: expected module, before, after and reason in every "
                             f"[[equivalent]], got {sorted(entry)}")
        table[f"{entry['module']}: {entry['before']} → {entry['after']}"] = entry["reason"]
    return table


def first_failure(output: str) -> str:
    """The first failing test in pytest's ``-q`` output (``FAILED path::name``), else a line."""
    match = re.search(r"^(?:FAILED|ERROR) (\S+)", output, re.MULTILINE)
    return match.group(1) if match else (output.strip().splitlines() or ["(no output)"])[-1]


def recheck_one(survivor: Survivor, command: str, known: dict[str, str]) -> tuple[str, str]:
    """(verdict, detail) of one survivor; the module is restored whatever happens."""
    if survivor.key in known:
        return "EQUIVALENT", known[survivor.key]
    module = ROOT / survivor.module
    original = module.read_bytes()
    try:
        applied = subprocess.run(["patch", "-p1", "--forward", "--silent", "--no-backup-if-mismatch",
                                  "-r", "-"], input=survivor.diff, text=True, cwd=ROOT,
                                 capture_output=True)
        if applied.returncode != 0:
            return "GONE", "the diff no longer applies"
        done = subprocess.run(command, shell=True, cwd=ROOT, capture_output=True, text=True,
                              timeout=600)
        if done.returncode == 0:
            return "SURVIVED", ""
        return "KILLED", first_failure(done.stdout + done.stderr)
    finally:
        module.write_bytes(original)


def recheck_set(name: str) -> dict[str, int]:
    config = tomllib.loads((HERE / f"{name}.toml").read_text())
    command = config["cosmic-ray"]["test-command"]
    session = OUT / f"{name}.sqlite"
    if not session.is_file():
        raise SystemExit(f"recheck: expected {session} (run `mutants/run.py {name}` first), got none")
    known = equivalents(name)
    counts = {"KILLED": 0, "EQUIVALENT": 0, "SURVIVED": 0, "GONE": 0}
    lines = []
    for survivor in survivors(session):
        verdict, detail = recheck_one(survivor, command, known)
        counts[verdict] += 1
        lines.append(f"{verdict:10} {survivor.module}:{survivor.line} {survivor.operator}\n"
                     f"           {survivor.before}  →  {survivor.after}"
                     + (f"\n           {detail}" if detail else ""))
        print(lines[-1], flush=True)
    summary = f"recheck {name}: " + ", ".join(f"{v} {k.lower()}" for k, v in counts.items())
    (OUT / f"{name}.recheck.txt").write_text("\n".join(lines + [summary]) + "\n")
    print(summary, flush=True)
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="+", help="mutant sets with a session in mutants/out/")
    args = parser.parse_args(argv)
    left = 0
    for name in args.sets:
        left += recheck_set(name)["SURVIVED"]
    return 1 if left else 0


if __name__ == "__main__":
    sys.exit(main())
