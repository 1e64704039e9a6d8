"""Procedural benchmark and test scenes in numpy/OpenCV (not the Open3D training generator of
``edgeseg.synth``): exact box scenes for the preprocessing, 2-D aisle frames with FCN-like
unaries for the CRF."""
