"""Which BLAS numpy runs, and which of its kernels: reported beside every timing.

The CRF's mean field is batched small matrix products in numpy, so its speed is the BLAS
kernels' (issue 20). OpenBLAS picks its kernels for the CPU when it loads, unless
``OPENBLAS_CORETYPE`` names them; some machines set that variable because older OpenBLAS
builds computed wrong results on their CPUs. Forcing AVX2 kernels (``Haswell``) on a CPU with
AVX-512 made the CRF's batched products about 3x slower and the whole CRF stage 1.2-1.4x
slower on one of ours (docs/runtime.md, "The BLAS kernels"), so a report that does not say
which kernels ran does not say what was measured. The kernels cannot be changed once numpy
has loaded OpenBLAS: ``blas_hint`` says what to change before the process starts.

threadpoolctl (a dependency) finds the loaded libraries; nothing here imports torch.
"""

from __future__ import annotations

import os
from typing import Any

# OpenBLAS's names for its kernel sets that use AVX-512 (its ``openblas_get_corename``).
_AVX512_KERNELS = frozenset({"skylakex", "cooperlake", "sapphirerapids"})


def blas_info() -> dict[str, Any] | None:
    """numpy's BLAS as threadpoolctl reads it: ``{"library": "openblas", "version": "0.3.31…",
    "kernels": "SkylakeX", "threads": 2, "coretype_env": "Haswell" | None}`` (``kernels``
    None where the library does not say), or None where no BLAS is loaded in this process.

    ``coretype_env`` is ``OPENBLAS_CORETYPE`` as this process sees it; OpenBLAS read it when it
    loaded, so it forced ``kernels`` when set."""
    import numpy  # loads numpy's BLAS, so that threadpoolctl can see it
    from threadpoolctl import threadpool_info

    entries = [e for e in threadpool_info() if e.get("user_api") == "blas"]
    if not entries:
        return None
    # numpy's own copy first (its wheel bundles one in site-packages/numpy.libs, a prefix
    # match of the package's folder); another BLAS in the process (torch's, say) is not the
    # one the CRF's products use
    numpy_dir = os.path.dirname(numpy.__file__)
    entries.sort(key=lambda e: not str(e.get("filepath", "")).startswith(numpy_dir))
    entry = entries[0]
    return {"library": entry.get("internal_api"), "version": entry.get("version"),
            "kernels": entry.get("architecture"), "threads": entry.get("num_threads"),
            "coretype_env": os.environ.get("OPENBLAS_CORETYPE")}


def blas_hint(info: dict[str, Any] | None, cpu_flags: frozenset[str]) -> str | None:
    """A sentence for a report when ``OPENBLAS_CORETYPE`` forced OpenBLAS onto kernels without
    AVX-512 on a CPU that has it (``cpu_flags``: /proc/cpuinfo's), else None."""
    if not info or info.get("library") != "openblas" or not info.get("coretype_env"):
        return None
    kernels = str(info.get("kernels") or "")
    if "avx512f" not in cpu_flags or kernels.lower() in _AVX512_KERNELS:
        return None
    return (f"OPENBLAS_CORETYPE={info['coretype_env']} makes numpy's OpenBLAS "
            f"{info.get('version')} run its {kernels} kernels on a CPU with AVX-512, so the "
            "CRF's products run slower than this CPU allows (docs/runtime.md, \"The BLAS "
            "kernels\"). Where that OpenBLAS is current (numpy's bundled one is), unset "
            "OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE before the process starts.")


def blas_summary(info: dict[str, Any] | None) -> str:
    """One phrase for a report's environment line: "OpenBLAS 0.3.31 (SkylakeX kernels)"."""
    if not info:
        return "no BLAS found"
    forced = f", OPENBLAS_CORETYPE={info['coretype_env']}" if info.get("coretype_env") else ""
    return f"{info.get('library')} {info.get('version')} ({info.get('kernels')} kernels{forced})"
