"""Synthetic warehouse RGB-D data (thesis ch. 5: "generation of different views from 3D models").

Scene YAML (``scene_config``) → sampled layout (``layout``, ``objects``, ``geometry``) →
Open3D ray casting, texturing and shading (``render``, ``textures``) → sensor models
(``sensor``) → dataset folder (``dataset_writer``). Data-side code: imports Open3D inside the
functions that cast rays; never imported by ``edgeseg`` or ``edgeseg.runtime``.
"""
