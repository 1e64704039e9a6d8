"""What a manifest says about accuracy against latency: time against MACs per variant, the
Pareto flags, and the Pareto plot (``pareto.png``).

Time against MACs: a variant is compared with the dense graph of its precision (``X+int8``
with ``int8``, any other with ``fp32``); ``mac_ratio`` = reference MACs / variant MACs,
``speedup`` = reference ms / variant ms per engine and size, and ``follows`` = speedup /
mac_ratio (1 = the time fell as much as the MACs; the goal for structured pruning is ≥ 0.8).
Pareto: per engine and size, a row is on the front when no other row is at least as fast and
at least as accurate (mIU) and strictly better in one of the two.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from edgeseg.atomic import atomic_write

ENGINES = ("ort", "openvino")


def reference_of(variant: str) -> str | None:
    """The dense graph of the same precision a variant's time is compared with."""
    if variant == "fp32":
        return None
    return "int8" if variant.endswith("+int8") else "fp32"


def _ms(row: dict[str, Any], engine: str, size: str) -> float | None:
    value = (row.get("latency_ms") or {}).get(engine, {}).get(size)
    return float(value) if isinstance(value, (int, float)) else None


def time_against_macs(rows: list[dict[str, Any]], sizes: list[str]) -> dict[str, dict[str, Any]]:
    """{variant: {"reference", "mac_ratio", "speedup": {engine: {size: x}}, "follows": …}}."""
    by_name = {row["variant"]: row for row in rows}
    out: dict[str, dict[str, Any]] = {}
    for row in rows:
        ref_name = reference_of(row["variant"])
        ref = by_name.get(ref_name) if ref_name else None
        if ref is None:
            continue
        mac_ratio = ref["macs"] / row["macs"] if row["macs"] else None
        speedup: dict[str, dict[str, float]] = {}
        follows: dict[str, dict[str, float]] = {}
        for engine in ENGINES:
            for size in sizes:
                a, b = _ms(ref, engine, size), _ms(row, engine, size)
                if a is None or b is None or not b > 0:
                    continue
                speedup.setdefault(engine, {})[size] = a / b
                if mac_ratio:
                    follows.setdefault(engine, {})[size] = (a / b) / mac_ratio
        out[row["variant"]] = {"reference": ref_name, "mac_ratio": mac_ratio, "speedup": speedup,
                               "follows": follows}
    return out


def pareto_flags(rows: list[dict[str, Any]], engine: str, size: str) -> dict[str, bool]:
    """{variant: on the front} over rows with both a latency and an mIU."""
    points = {}
    for row in rows:
        ms, metrics = _ms(row, engine, size), row.get("metrics")
        if ms is not None and metrics is not None:
            points[row["variant"]] = (ms, metrics["mIU"])
    return {name: not any(o_ms <= ms and o_miu >= miu and (o_ms < ms or o_miu > miu)
                          for other, (o_ms, o_miu) in points.items() if other != name)
            for name, (ms, miu) in points.items()}


def write_pareto_plot(rows: list[dict[str, Any]], path: str | Path, *, engine: str, size: str,
                      title: str) -> Path | None:
    """mIU against latency, the front joined and labelled; None without matplotlib or points."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    flags = pareto_flags(rows, engine, size)
    if not flags:
        return None
    points = {r["variant"]: (_ms(r, engine, size), r["metrics"]["mIU"])
              for r in rows if r["variant"] in flags}
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    for name, (ms, miu) in points.items():
        ax.scatter(ms, miu, color="tab:red" if flags[name] else "tab:gray", zorder=3)
        ax.annotate(name, (ms, miu), textcoords="offset points", xytext=(4, 4), fontsize=8)
    front = sorted(p for n, p in points.items() if flags[n])
    ax.plot([p[0] for p in front], [p[1] for p in front], color="tab:red", lw=1, zorder=2)
    ax.set_xlabel(f"{engine} latency at {size} (ms, batch 1)")
    ax.set_ylabel("mIU")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp))
    plt.close(fig)
    return Path(path)
