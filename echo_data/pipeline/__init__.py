"""Stages that turn a dataset into model inputs: voxel volumes, teacher features."""
