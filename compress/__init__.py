"""Compression (installed as ``edgeseg.compress``): one module per technique (thesis ch. 5).

- ``pruning``: magnitude keep-masks on plain ``{name: ndarray}`` weights (framework-free);
- ``magnitude``: gradual magnitude pruning of a net with fine-tuning, and its packed storage;
- ``fc6_reduce``: the 7x7 fc6 decimated to 3x3 x 1/4 channels (DeepLab-LargeFOV);
- ``structured``: whole-filter removal (torch-pruning) and the MAC count;
- ``hashing``: HashedNets layers and their in-graph ONNX rebuilding;
- ``int8``: ONNX Runtime static QDQ quantisation and the accuracy guard;
- ``finetune``: the brief fine-tuning the weight-changing steps share.

Torch steps change a net (then ``edgeseg.export`` traces it); graph steps map an
``onnx.ModelProto`` to another, keeping its metadata.
"""

from edgeseg.compress.pruning import apply_masks, magnitude_prune_masks, sparsity_of

__all__ = ["apply_masks", "magnitude_prune_masks", "sparsity_of"]
