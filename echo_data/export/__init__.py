"""Datasets out of format v1: one module per target (LeRobotDataset v3.0, rerun recordings).

The modules are imported by name (`echo_data.export.lerobot`, `echo_data.export.rerun_recording`) so that each
pulls in only its own dependencies.
"""
