"""Torch models: the voxel classifier (background / grain interior / grain boundary) and, later,
the learned contact-detection surrogate. Imports lsdem and imaging; lsdem never imports this."""

from .classifier import (
    CLASSES,
    ModelError,
    VoxelClassifier,
    boundary_annotations,
    class_iou,
    mean_entropy,
    train_classifier,
)
from .scan_match import ScanCharacteristics, estimate_scan_characteristics
from .train_matched import estimate_size_range, train_matched_classifier

__all__ = [
    "CLASSES",
    "ModelError",
    "VoxelClassifier",
    "boundary_annotations",
    "class_iou",
    "mean_entropy",
    "train_classifier",
    "ScanCharacteristics",
    "estimate_scan_characteristics",
    "estimate_size_range",
    "train_matched_classifier",
]
