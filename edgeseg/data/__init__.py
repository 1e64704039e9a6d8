"""Datasets: the folder format, the reader and its validation, augmentation, class balancing.

numpy/OpenCV only. The torch ``Dataset`` lives in ``edgeseg.data.torch_dataset`` and is
imported by training code only (never from here, never by ``edgeseg.runtime``).
"""
