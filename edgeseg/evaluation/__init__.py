"""``edgeseg eval``: a model (checkpoint or ONNX) on a dataset split → the thesis's metrics.

numpy/OpenCV/ONNX Runtime only at import; the checkpoint predictor imports torch when used.
"""
