"""From a robot's recording to labelled frames: select, pre-label, import (docs/real-data.md).

- ``select``: rank a dataset's frames by the model's uncertainty, skip near-duplicates.
- ``regions``: label images ↔ ordered polygons (lossless, holes and touching regions kept).
- ``cvat``, ``coco``, ``labelme``, ``label_studio``: the annotation formats (one module each).
- ``prelabel``: a model's labels as editable annotations in one of those formats.
- ``importer``: a corrected export back into the dataset format, depth and camera carried over.

No torch: models run through the edge runtime (ONNX).
"""
