"""Run a training command for a wall-clock budget and record when each validation row appears.

    python docs/training_speed/timed_run.py BUDGET_S RUN_DIR OUT.json edgeseg train ... --out RUN_DIR

Polls RUN_DIR/<stage>/val_log.csv every 2 s; writes OUT.json with (wall s since start, stage,
step, val mIU, person IU) per row, the load average once a minute and the return code. At the
budget it sends SIGINT (the loop checkpoints and exits 130). The time-to-accuracy figures of
docs/training.md "Training speed" (tta_*.json beside this file) were taken with it.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def main() -> int:
    budget, out, log_path = float(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    command = sys.argv[4:]
    start = time.perf_counter()
    with open(f"{log_path}.out", "w") as output:
        proc = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT)
        seen: set[tuple[str, int]] = set()
        rows: list[dict] = []
        loads: list[float] = []

        def poll() -> None:
            for stage in ("rgb", "rgbh", "crf"):
                path = out / stage / "val_log.csv"
                if not path.is_file():
                    continue
                with open(path) as handle:
                    for row in csv.DictReader(handle):
                        key = (stage, int(row["step"]))
                        if key in seen or not row.get("mIU"):
                            continue
                        seen.add(key)
                        person = row.get("IU_person")
                        rows.append({"wall_s": round(time.perf_counter() - start, 1),
                                     "stage": stage, "step": key[1], "mIU": float(row["mIU"]),
                                     "IU_person": float(person) if person else None})

        next_load = 0.0
        while proc.poll() is None:
            time.sleep(2)
            poll()
            elapsed = time.perf_counter() - start
            if elapsed >= next_load:
                loads.append(os.getloadavg()[0])
                next_load += 60
            if elapsed > budget:
                proc.send_signal(signal.SIGINT)
                proc.wait()
                break
        poll()
    log_path.write_text(json.dumps({"budget_s": budget, "wall_s": time.perf_counter() - start,
                                    "cmd": command, "rows": rows, "load_1min_samples": loads,
                                    "returncode": proc.returncode}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
