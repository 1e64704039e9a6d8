"""edgeseg.blas: which BLAS kernels numpy runs (OpenBLAS obeys OPENBLAS_CORETYPE when it
loads, so a child process that sets it is the independent source) and when reports warn."""

from __future__ import annotations

import glob
import importlib.util
import json
import os
import platform
import subprocess
import sys

import pytest

from edgeseg.blas import AVX512_KERNELS, blas_hint, blas_info, blas_summary
from edgeseg.reports.report import cpu_flags

_PROBE = "import json; from edgeseg.blas import blas_info; print(json.dumps(blas_info()))"


def _child_info(coretype: str | None, first: str = "") -> dict:
    """blas_info() in a fresh process with OPENBLAS_CORETYPE = coretype (None: unset, and
    OPENBLAS_L2_SIZE with it), after running ``first``."""
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    if coretype is not None:
        env["OPENBLAS_CORETYPE"] = coretype
    out = subprocess.run([sys.executable, "-c", first + "\n" + _PROBE], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


def _numpy_openblas_on_x86() -> bool:
    info = blas_info()
    return (platform.machine().lower() in ("x86_64", "amd64") and bool(info)
            and info["library"] == "openblas" and info["numpy_bundled"])


@pytest.mark.skipif(not _numpy_openblas_on_x86(),
                    reason="threadpoolctl finds no OpenBLAS of numpy's wheel, or not on x86-64")
def test_blas_info_names_the_kernels_openblas_was_told_to_run():
    # Sandybridge (AVX) runs on every x86-64 CPU we use; Haswell needs AVX2, which they all have
    for coretype in ("Sandybridge", "Haswell"):
        info = _child_info(coretype)
        assert info["library"] == "openblas" and info["kernels"] == coretype
        assert info["coretype_env"] == coretype and info["threads"] >= 1
        assert info["numpy_bundled"]
    own = _child_info(None)
    assert own["coretype_env"] is None and own["version"] == blas_info()["version"]
    # OpenBLAS's own choice on a CPU with AVX-512 is one of the names the hint counts as
    # AVX-512 kernels: else the hint would misread every such machine
    if "avx512f" in cpu_flags():
        assert own["kernels"].lower() in AVX512_KERNELS
    else:
        assert own["kernels"].lower() not in AVX512_KERNELS


@pytest.mark.skipif(not _numpy_openblas_on_x86(),
                    reason="threadpoolctl finds no OpenBLAS of numpy's wheel, or not on x86-64")
def test_blas_info_reports_numpys_copy_when_another_blas_loaded_first():
    """scipy's wheel bundles an OpenBLAS of its own. Loaded before numpy (ctypes, so that
    numpy's copy comes second in the process's library list, which threadpoolctl follows), it
    is the first BLAS threadpoolctl lists, and still not the one numpy's products run on."""
    import numpy

    spec = importlib.util.find_spec("scipy")  # finds the package without importing numpy
    libs = sorted(glob.glob(os.path.join(os.path.dirname(os.path.dirname(spec.origin)),
                                         "scipy.libs", "libscipy_openblas*.so"))) if spec else []
    if not libs:
        pytest.skip("no scipy wheel with its own OpenBLAS here")
    first = f"import ctypes; ctypes.CDLL({libs[0]!r})"
    numpy_dir = os.path.realpath(os.path.dirname(numpy.__file__))
    plain = _child_info("Haswell")
    other_first = _child_info("Haswell", first=first + "\nimport threadpoolctl\n"
                              "assert 'scipy.libs' in threadpoolctl.threadpool_info()[0]['filepath']")
    assert plain["filepath"].startswith(numpy_dir) and plain["numpy_bundled"]
    assert other_first["filepath"] == plain["filepath"] and other_first["numpy_bundled"]


def test_blas_info_without_numpys_copy_reports_the_first_blas(monkeypatch):
    import threadpoolctl

    other = {"user_api": "blas", "internal_api": "mkl", "filepath": "/opt/vendor/libmkl_rt.so.2",
             "version": "2024.2", "num_threads": 4, "threading_layer": "intel"}
    openmp = {"user_api": "openmp", "internal_api": "openmp", "filepath": "/usr/lib/libgomp.so.1",
              "version": None, "num_threads": 2}
    monkeypatch.setattr(threadpoolctl, "threadpool_info", lambda: [openmp, other])
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Haswell")
    info = blas_info()
    assert info == {"library": "mkl", "version": "2024.2", "kernels": None, "threads": 4,
                    "filepath": "/opt/vendor/libmkl_rt.so.2", "numpy_bundled": False,
                    "coretype_env": "Haswell"}
    assert blas_hint(info, frozenset({"avx512f"})) is None  # not OpenBLAS: the variable is moot
    monkeypatch.setattr(threadpoolctl, "threadpool_info", lambda: [openmp])
    assert blas_info() is None


AVX512 = frozenset({"avx2", "avx512f", "fma"})
AVX2 = frozenset({"avx2", "fma"})


def _info(kernels: str | None, env: str | None, library: str = "openblas",
          bundled: bool = True) -> dict:
    return {"library": library, "version": "0.3.31", "kernels": kernels, "threads": 2,
            "numpy_bundled": bundled, "coretype_env": env}


def test_blas_hint_only_for_forced_kernels_below_the_cpu():
    hint = blas_hint(_info("Haswell", "Haswell"), AVX512)
    assert hint is not None and hint.startswith("OPENBLAS_CORETYPE=Haswell makes numpy's "
                                                "bundled OpenBLAS 0.3.31 run its Haswell kernels")
    assert "unset OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE" in hint
    assert "the OpenBLAS numpy loaded" in blas_hint(_info("Haswell", "Haswell", bundled=False),
                                                    AVX512)
    assert blas_hint(_info("Zen", "ZEN"), AVX512) is not None  # Zen's kernels are AVX2 ones
    assert blas_hint(_info("SkylakeX", "SkylakeX"), AVX512) is None  # AVX-512 kernels
    assert blas_hint(_info("Cooperlake", "Cooperlake"), AVX512) is None
    assert blas_hint(_info("Haswell", "Haswell"), AVX2) is None  # all this CPU has
    assert blas_hint(_info("Haswell", None), AVX512) is None  # OpenBLAS's own choice
    # the variable did not decide them (a build for one CPU ignores it), or nobody knows them
    assert blas_hint(_info("Haswell", "Sandybridge"), AVX512) is None
    assert blas_hint(_info(None, "Haswell"), AVX512) is None
    assert blas_hint(_info("Haswell", "Haswell", library="mkl"), AVX512) is None
    assert blas_hint(None, AVX512) is None


def test_blas_summary_reads_as_one_phrase():
    assert blas_summary(_info("SkylakeX", None)) == "openblas 0.3.31 (SkylakeX kernels)"
    assert (blas_summary(_info("Haswell", "Haswell"))
            == "openblas 0.3.31 (Haswell kernels, OPENBLAS_CORETYPE=Haswell)")
    assert blas_summary(_info(None, None)) == "openblas 0.3.31 (kernels unknown)"
    assert blas_summary(None) == "BLAS not identified"
