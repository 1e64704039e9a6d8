"""The runtime's ``auto`` choices on a CPU without AVX-512 and bf16, emulated on this one.

``docs/runtime_ab/avx2_only.c``, preloaded into a child process, makes its CPUID instructions
trap (Linux CPUID faulting) and answers them with AVX-512, AVX512_BF16, VNNI and AMX cleared.
The libraries then see an AVX2-only CPU while /proc/cpuinfo still lists the flags, so the test
shows which view edgeseg's choices follow: OpenVINO's bf16 must be neither measured nor
accepted where OpenVINO has no bf16 kernels, whatever the kernel's flag list says.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from edgeseg.reports.report import cpu_flags
from edgeseg.runtime.engines import openvino_available

SHIM = Path(__file__).resolve().parents[1] / "docs" / "runtime_ab" / "avx2_only.c"

CHILD = r"""
import json
try:  # numpy's own reading of CPUID (numpy 2; numpy 1 keeps it in numpy.core)
    from numpy._core._multiarray_umath import __cpu_features__
except ImportError:
    from numpy.core._multiarray_umath import __cpu_features__
from edgeseg.errors import InputError
from edgeseg.pretrained import default_model_path
from edgeseg.runtime import RuntimeConfig, Segmenter
from edgeseg.runtime.engines import OpenVinoEngine, openvino_capabilities

path = default_model_path("runtime")
seg = Segmenter.from_onnx(path, RuntimeConfig(engine="openvino", threads=1))
try:
    OpenVinoEngine(path, 1, "bf16")
    bf16 = "opened"
except InputError as err:
    bf16 = str(err)
print(json.dumps({"numpy_avx512f": bool(__cpu_features__["AVX512F"]),
                  "capabilities": sorted(openvino_capabilities()),
                  "measured": sorted([t.engine, t.precision] for t in seg.engine_choice.timings),
                  "precision": seg.engine.precision, "bf16": bf16}))
"""


def _can_mask() -> str:
    """Why the emulation cannot run here ("" where it can)."""
    if platform.system() != "Linux" or platform.machine() != "x86_64":
        return "CPUID faulting is a Linux x86-64 feature"
    if "cpuid_fault" not in cpu_flags():
        return "this CPU or hypervisor cannot fault CPUID (no cpuid_fault in /proc/cpuinfo)"
    if shutil.which("cc") is None:
        return "no C compiler to build the CPUID shim"
    if not openvino_available():
        return "the [openvino] extra is not installed"
    return ""


def _child(tmp_path: Path, preload: Path | None) -> dict:
    env = dict(os.environ, EDGESEG_CACHE_DIR=str(tmp_path / ("cache_masked" if preload else "cache")))
    if preload is not None:
        env["LD_PRELOAD"] = str(preload)
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                          text=True, timeout=300)
    if preload is not None and done.returncode == 3 and "cannot fault CPUID" in done.stderr:
        pytest.skip("CPUID faulting is refused here (e.g. a seccomp filter on arch_prctl)")
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(bool(_can_mask()), reason=_can_mask() or "runs")
def test_openvino_bf16_follows_what_openvino_sees_not_the_flag_list(tmp_path) -> None:
    # LD_PRELOAD splits at spaces and colons, which a tmp_path may hold.
    shim = Path(tempfile.mkdtemp(prefix="avx2_only")) / "avx2_only.so"
    try:
        subprocess.run(["cc", "-O2", "-shared", "-fPIC", "-o", str(shim), str(SHIM), "-ldl"],
                       check=True, timeout=120)
        masked = _child(tmp_path, shim)
    finally:
        shutil.rmtree(shim.parent, ignore_errors=True)
    # The shim took effect: numpy's own CPUID reading lost AVX-512, and so did OpenVINO's.
    assert masked["numpy_avx512f"] is False
    assert "BF16" not in masked["capabilities"] and "FP32" in masked["capabilities"]
    # engine openvino, precision auto: fp32 alone is measured beside the reference, and kept.
    assert masked["measured"] == [["onnxruntime", "as stored"], ["openvino", "fp32"]]
    assert masked["precision"] == "fp32"
    assert "expected a CPU on which OpenVINO has bf16 kernels" in masked["bf16"]
    assert "FP32" in masked["bf16"]
    # The same child unmasked, on this CPU: bf16 measured and accepted exactly where OpenVINO
    # lists it, which it must where the flag list has AVX512_BF16 or AMX (OpenVINO also finds
    # bf16 kernels on some AVX2 CPUs whose extensions the list does not name).
    native = _child(tmp_path, None)
    listed = "BF16" in native["capabilities"]
    assert native["numpy_avx512f"] is ("avx512f" in cpu_flags())
    if {"avx512_bf16", "amx_bf16"} & cpu_flags():
        assert listed
    assert (["openvino", "bf16"] in native["measured"]) is listed
    assert (native["bf16"] == "opened") is listed
