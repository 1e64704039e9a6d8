"""edgeseg: RGB-D semantic segmentation for warehouse robots.

Importing the package is cheap on purpose: no torch, no open3d, no onnxruntime. Heavy
libraries are imported inside the functions that need them, so a robot process that embeds
``edgeseg.runtime`` pays only for numpy and OpenCV.
"""

__version__ = "0.1.0"

from edgeseg.errors import ConfigError, EdgesegError, InputError, PlaneNotFoundError

__all__ = ["ConfigError", "EdgesegError", "InputError", "PlaneNotFoundError", "__version__"]
