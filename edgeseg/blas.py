"""Which BLAS numpy runs, and which of its kernels: reported beside every timing.

The CRF's mean field is batched small matrix products in numpy, so its speed is the BLAS
kernels' (issue 20). OpenBLAS picks its kernels for the CPU when it loads, unless
``OPENBLAS_CORETYPE`` names them; some machines set that variable because older OpenBLAS
builds computed wrong results on their CPUs. Forcing AVX2 kernels (``Haswell``) on a CPU with
AVX-512 made the CRF's batched products about 3x slower and the whole CRF stage 1.2-1.4x
slower on one of ours (docs/runtime.md, "The BLAS kernels"), so a report that does not say
which kernels ran does not say what was measured. The kernels cannot be changed once numpy
has loaded OpenBLAS: ``blas_hint`` says what to change before the process starts.

threadpoolctl (a dependency; 3.5 or later reads numpy 2's ``scipy_``-prefixed OpenBLAS) finds
the loaded libraries; nothing here imports torch.
"""

from __future__ import annotations

import os
from typing import Any

# OpenBLAS's names for its kernel sets that use AVX-512 (its ``openblas_get_corename``).
AVX512_KERNELS = frozenset({"skylakex", "cooperlake", "sapphirerapids"})


def blas_info() -> dict[str, Any] | None:
    """numpy's BLAS as threadpoolctl reads it, or None where it finds no BLAS in this process:
    ``{"library": "openblas", "version": "0.3.31.188.0", "kernels": "SkylakeX", "threads": 2,
    "filepath": ".../numpy.libs/libscipy_openblas64_-….so", "numpy_bundled": True,
    "coretype_env": "Haswell" | None}``.

    kernels: None where the library does not say. numpy_bundled: the library is the copy in
    numpy's wheel (False: another BLAS of the process, the first threadpoolctl lists).
    coretype_env: ``OPENBLAS_CORETYPE`` as this process sees it now; OpenBLAS read it when it
    loaded."""
    import numpy  # loads numpy's BLAS, so that threadpoolctl can see it
    from threadpoolctl import threadpool_info

    entries = [e for e in threadpool_info() if e.get("user_api") == "blas"]
    if not entries:
        return None
    # numpy's own copy first: its wheel bundles one in site-packages/numpy.libs, a prefix match
    # of the package's folder (threadpoolctl gives real paths, so this one is resolved too);
    # another BLAS in the process (scipy's, torch's) is not the one the CRF's products use
    numpy_dir = os.path.realpath(os.path.dirname(numpy.__file__))
    bundled = [e for e in entries if str(e.get("filepath", "")).startswith(numpy_dir)]
    entry = (bundled or entries)[0]
    return {"library": entry.get("internal_api"), "version": entry.get("version"),
            "kernels": entry.get("architecture"), "threads": entry.get("num_threads"),
            "filepath": entry.get("filepath"), "numpy_bundled": bool(bundled),
            "coretype_env": os.environ.get("OPENBLAS_CORETYPE")}


def blas_hint(info: dict[str, Any] | None, cpu_flags: frozenset[str]) -> str | None:
    """A sentence for a report when ``OPENBLAS_CORETYPE`` forced OpenBLAS onto kernels without
    AVX-512 on a CPU that has it (``cpu_flags``: /proc/cpuinfo's), else None. "Forced" means
    the kernels running are the ones the variable names (an OpenBLAS built for one CPU
    ignores it); unknown kernels give no hint."""
    if not info or info.get("library") != "openblas":
        return None
    kernels, forced = str(info.get("kernels") or ""), str(info.get("coretype_env") or "")
    if not kernels or kernels.lower() != forced.lower():
        return None
    if "avx512f" not in cpu_flags or kernels.lower() in AVX512_KERNELS:
        return None
    which = "numpy's bundled OpenBLAS" if info.get("numpy_bundled") else "the OpenBLAS numpy loaded"
    return (f"OPENBLAS_CORETYPE={forced} makes {which} {info.get('version')} run its {kernels} "
            "kernels on a CPU with AVX-512, so the CRF's products run slower than this CPU "
            "allows (docs/runtime.md, \"The BLAS kernels\"). Where that OpenBLAS is current "
            "(numpy's bundled one is), unset OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE before the "
            "process starts.")


def blas_summary(info: dict[str, Any] | None) -> str:
    """One phrase for a report's environment line, e.g. "openblas 0.3.31.188.0 (SkylakeX
    kernels)"; "BLAS not identified" where ``blas_info`` found none (or an older report has
    no entry)."""
    if not info:
        return "BLAS not identified"
    kernels = f"{info['kernels']} kernels" if info.get("kernels") else "kernels unknown"
    forced = f", OPENBLAS_CORETYPE={info['coretype_env']}" if info.get("coretype_env") else ""
    return f"{info.get('library')} {info.get('version')} ({kernels}{forced})"
