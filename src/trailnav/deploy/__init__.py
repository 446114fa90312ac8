"""Deployment: weights files, ONNX / OpenVINO export, int8 calibration, inference backends, benchmarks.

Main entry points: ``weights.save_weights / load_weights / default_model_path``,
``backends.create_backend(name, model_path)``, ``export.export_onnx / export_openvino``.
"""
