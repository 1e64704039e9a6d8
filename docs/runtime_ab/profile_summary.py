"""The summary the profile A/B scripts of this folder print: each run's p50 stage times (and
its BLAS kernels), the share outside ``infer``, the on-demand calls, and per side the median
of the runs' p50s.

    python profile_summary.py PAIRS SIDE [SIDE ...]

run in the folder holding ``SIDE_1/profile.json`` … ``SIDE_PAIRS/profile.json``.
"""
from __future__ import annotations

import json
import statistics
import sys


def main() -> int:
    pairs, sides = int(sys.argv[1]), sys.argv[2:]
    for side in sides:
        reps = [json.load(open(f"{side}_{r}/profile.json")) for r in range(1, pairs + 1)]
        for r, rep in enumerate(reps, 1):
            st = rep["stages_ms"]
            out = sum(st[k]["p50"] for k in ("scale", "preprocess", "crf", "upsample"))
            tot = sum(st[k]["p50"] for k in ("scale", "preprocess", "infer", "crf", "upsample"))
            od = rep.get("on_demand_ms", {})
            blas = (rep["environment"].get("blas") or {}).get("kernels", "?")
            print(side, r, f"BLAS {blas}", " ".join(f"{k} {v['p50']:.2f}" for k, v in st.items()),
                  f"outside {100 * out / tot:.0f} %",
                  " ".join(f"{k} {v['p50']:.2f} / {v['p99']:.2f}" for k, v in od.items()))
        for k in ("preprocess", "infer", "crf", "upsample", "total"):
            print(side, "median", k, round(statistics.median(rep["stages_ms"][k]["p50"] for rep in reps), 2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
