"""Readers and writers for depth-camera files: PCD point clouds, 16-bit depth PNGs."""

from edgeseg.io.depth_png import read_depth_png, write_depth_png
from edgeseg.io.frames import load_frame, read_rgb
from edgeseg.io.pcd import PointCloudFile, read_pcd, write_pcd

__all__ = ["PointCloudFile", "load_frame", "read_depth_png", "read_pcd", "read_rgb", "write_depth_png",
           "write_pcd"]
