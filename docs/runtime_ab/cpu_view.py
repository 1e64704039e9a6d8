"""What the runtime's libraries see of this CPU: the vector extensions numpy dispatches to,
OpenCV's dispatched optimisations ('?' where the CPU lacks them), OpenBLAS's kernels and
OpenVINO's CPU capabilities. ``avx2_ab.sh`` prints it for each side, so that the emulated
AVX2-only side shows it took effect (ONNX Runtime has no such query; its time shows it).

    python cpu_view.py
"""
from __future__ import annotations

import cv2
import numpy as np

try:  # numpy's runtime dispatch view (numpy 2; numpy 1 keeps it in numpy.core)
    from numpy._core._multiarray_umath import __cpu_features__
except ImportError:
    from numpy.core._multiarray_umath import __cpu_features__

from edgeseg.blas import blas_info


def main() -> None:
    wanted = ("AVX2", "FMA3", "AVX512F", "AVX512_SKX", "AVX512_ICL", "AVX512_SPR")
    print("numpy", np.__version__, "dispatch:",
          " ".join(f"{name}={'yes' if __cpu_features__.get(name) else 'no'}" for name in wanted))
    print("OpenCV", cv2.__version__, "dispatch:", cv2.getCPUFeaturesLine())
    info = blas_info()
    print("BLAS:", info.get("library") if info else None, info.get("kernels") if info else None)
    try:
        import openvino
    except ImportError:
        print("OpenVINO: not installed")
    else:
        caps = openvino.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
        print("OpenVINO", openvino.__version__, "CPU capabilities:", " ".join(caps))


if __name__ == "__main__":
    main()
