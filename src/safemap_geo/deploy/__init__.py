"""Deployment: an exportable inference graph of the map models and its ONNX export / onnxruntime runner."""

from safemap_geo.deploy.graph import (
    INPUT_NAMES,
    OUTPUT_NAMES,
    DenseGPVR,
    DenseLifter,
    MapExportGraph,
    csr_to_padded,
)

__all__ = ["INPUT_NAMES", "OUTPUT_NAMES", "DenseGPVR", "DenseLifter", "MapExportGraph", "csr_to_padded"]
