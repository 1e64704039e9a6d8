"""edgeseg.blas: which BLAS kernels numpy runs (OpenBLAS obeys OPENBLAS_CORETYPE when it
loads, so a child process that sets it is the independent source) and when reports warn."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from edgeseg.blas import blas_hint, blas_info, blas_summary

_PROBE = "import json; from edgeseg.blas import blas_info; print(json.dumps(blas_info()))"


def _child_info(coretype: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    if coretype is not None:
        env["OPENBLAS_CORETYPE"] = coretype
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out)


def _openblas() -> bool:
    info = blas_info()
    return bool(info) and info["library"] == "openblas"


@pytest.mark.skipif(not _openblas(), reason="numpy here does not use OpenBLAS")
def test_blas_info_names_the_kernels_openblas_was_told_to_run():
    # Sandybridge (AVX) runs on every x86-64 CPU we use; Haswell needs AVX2, which they all have
    for coretype in ("Sandybridge", "Haswell"):
        info = _child_info(coretype)
        assert info["library"] == "openblas" and info["kernels"] == coretype
        assert info["coretype_env"] == coretype and info["threads"] >= 1
    own = _child_info(None)
    assert own["coretype_env"] is None and own["kernels"]
    assert own["version"] == blas_info()["version"]


AVX512 = frozenset({"avx2", "avx512f", "fma"})
AVX2 = frozenset({"avx2", "fma"})


def _info(kernels: str, env: str | None, library: str = "openblas") -> dict:
    return {"library": library, "version": "0.3.31", "kernels": kernels, "threads": 2,
            "coretype_env": env}


def test_blas_hint_only_for_forced_kernels_below_the_cpu():
    hint = blas_hint(_info("Haswell", "Haswell"), AVX512)
    assert hint is not None and "OPENBLAS_CORETYPE=Haswell" in hint and "Haswell kernels" in hint
    assert "unset OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE" in hint
    assert blas_hint(_info("Zen", "Zen"), AVX512) is not None  # Zen's kernels are AVX2 ones
    assert blas_hint(_info("SkylakeX", "SkylakeX"), AVX512) is None  # AVX-512 kernels
    assert blas_hint(_info("Cooperlake", "Cooperlake"), AVX512) is None
    assert blas_hint(_info("Haswell", "Haswell"), AVX2) is None  # all this CPU has
    assert blas_hint(_info("Haswell", None), AVX512) is None  # OpenBLAS's own choice
    assert blas_hint(_info("Haswell", "Haswell", library="mkl"), AVX512) is None
    assert blas_hint(None, AVX512) is None


def test_blas_summary_reads_as_one_phrase():
    assert blas_summary(_info("SkylakeX", None)) == "openblas 0.3.31 (SkylakeX kernels)"
    assert (blas_summary(_info("Haswell", "Haswell"))
            == "openblas 0.3.31 (Haswell kernels, OPENBLAS_CORETYPE=Haswell)")
    assert blas_summary(None) == "no BLAS found"
