"""usdinbetween: learned motion in-betweening for game pipelines.

Subpackages: ``usdinbetween.interchange`` (formats, skeletons, rig maps),
``usdinbetween.runtime`` (ONNX stepper, in-betweener, command line) and
``usdinbetween.train`` (PyTorch training, export, benchmark; needs the ``train`` extra).
"""
__version__ = "0.1.0"
