"""ONNX export of :class:`~safemap_geo.deploy.graph.MapExportGraph` and an onnxruntime runner.

``onnx`` / ``onnxruntime`` / ``onnxscript`` come with the ``[export]`` extra and are imported on use.

- :func:`export_onnx` traces the graph with ``torch.onnx.export`` (the ``torch.export`` based exporter), the
  batch axis dynamic, and writes the file atomically with the rig's metadata (camera names, image size,
  ``max_missing``) in the model's ``metadata_props``;
- :class:`OnnxMapRunner` loads it into an onnxruntime session (CPU provider by default) and runs it with the
  eager model's input checks (shapes against the stored rig, NaN / inf, a (B, N) bool mask, a view per sample,
  at most ``max_missing`` missing views), since the graph itself checks nothing.
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from safemap_geo.deploy.graph import INPUT_NAMES, OUTPUT_NAMES, MapExportGraph
from safemap_geo.utils.io import atomic_open

__all__ = ["BATCH_AXIS", "OnnxMapRunner", "export_onnx", "require_export_extra", "session_options"]

OPSET = 18
#: the name of the exported graphs' dynamic batch axis (both exporters)
BATCH_AXIS = "batch"


def require_export_extra() -> None:
    """Raise a one-line error naming the extra when onnx / onnxruntime / onnxscript are not installed."""
    missing = []
    for name in ("onnx", "onnxruntime", "onnxscript"):
        try:
            __import__(name)
        except ImportError:
            missing.append(name)
    if missing:
        raise ValueError(f"ONNX export needs {', '.join(missing)}: pip install 'safemap-geo[export]'")


def export_onnx(
    graph: MapExportGraph, path: str | os.PathLike, opset: int = OPSET, exporter: str = "dynamo"
) -> Path:
    """Export ``graph`` to ``path`` (ONNX, batch axis dynamic); returns the path.

    Args:
        graph: the inference graph.
        path: the ``.onnx`` file; written next to its destination and renamed into place.
        opset: ONNX opset.
        exporter: ``"dynamo"`` (``torch.export``, the maintained exporter) or ``"torchscript"`` (tracing;
            several times faster to export, the same operations).
    """
    if exporter not in ("dynamo", "torchscript"):
        raise ValueError(f"exporter must be 'dynamo' or 'torchscript', got {exporter!r}")
    require_export_extra()
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    graph.eval()
    inputs = graph.example_inputs(batch=2)
    names = {
        "input_names": list(INPUT_NAMES),
        "output_names": list(OUTPUT_NAMES),
        "opset_version": int(opset),
    }
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        if exporter == "dynamo":
            batch = torch.export.Dim(BATCH_AXIS, min=1, max=1024)
            program = torch.onnx.export(
                graph,
                inputs,
                dynamic_shapes={k: {0: batch} for k in INPUT_NAMES},
                dynamo=True,
                verbose=False,
                **names,
            )
            proto = program.model_proto
        else:
            buffer = io.BytesIO()
            torch.onnx.export(
                graph,
                inputs,
                buffer,
                dynamic_axes={k: {0: BATCH_AXIS} for k in (*INPUT_NAMES, *OUTPUT_NAMES)},
                dynamo=False,
                **names,
            )
            proto = onnx.load_model_from_string(buffer.getvalue())
    rig = graph.model.rig
    meta = {
        "kind": graph.kind,
        "cameras": json.dumps(list(rig.names)),
        "image_size": json.dumps(list(rig.image_size)),
        "max_missing": json.dumps(graph.max_missing),
        "inputs": json.dumps(list(INPUT_NAMES)),
        "outputs": json.dumps(list(OUTPUT_NAMES)),
    }
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = f"safemap.{key}", value
    with atomic_open(path, "wb") as f:  # bytes: onnx.save_model takes an fd-opened file's int name for a path
        f.write(proto.SerializeToString())
    return path


def session_options(threads: int | None = None, batch: int | None = None) -> Any:
    """onnxruntime session options for the map graph, as chosen by measurement
    (docs/results/2026-12-23_onnxruntime.md, ``benchmarks/profile_onnx.py``).

    Every graph optimisation (``ORT_ENABLE_ALL``, with its NCHWc convolution layout: ``EXTENDED`` and
    ``BASIC`` were 1.13x slower), sequential execution (the graph is one chain: ``ORT_PARALLEL`` with two
    inter-op threads was 1.8x slower), the memory pattern and arena on (off: no measurable change);
    ``threads`` intra-op threads (None: onnxruntime's default, every physical core; on a loaded 2-core
    machine two threads were 1.5x slower than one). With
    ``batch`` the graph's batch axis is fixed to that size when the session is built, so onnxruntime folds
    the graph's shape computations into constants.

    Args:
        threads: intra-op threads, >= 1, or None.
        batch: the batch size the session serves, or None (any).
    """
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.enable_mem_pattern = True
    options.enable_cpu_mem_arena = True
    options.inter_op_num_threads = 1
    if threads is not None:
        options.intra_op_num_threads = int(threads)
    if batch is not None:
        options.add_free_dimension_override_by_name(BATCH_AXIS, int(batch))
    return options


class OnnxMapRunner:
    """An exported map model in onnxruntime, with the eager model's input checks.

    Args:
        path: the ``.onnx`` file of :func:`export_onnx`.
        threads: intra-op threads (None: onnxruntime's default); see :func:`session_options`.
        providers: onnxruntime execution providers (default CPU).
        batch: serve this batch size only, with the graph specialised to it (see :func:`session_options`);
            None: any batch size.

    ``runner(images (B, N, 3, H, W) float, view_mask (B, N) bool | None) -> (pred_logits, pred_points)`` as
    numpy arrays; tensors or arrays in.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        threads: int | None = None,
        providers: list[str] | None = None,
        batch: int | None = None,
    ) -> None:
        require_export_extra()
        import onnxruntime as ort

        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads must be >= 1 or None, got {threads}")
        if batch is not None and int(batch) < 1:
            raise ValueError(f"batch must be >= 1 or None, got {batch}")
        self.threads = None if threads is None else int(threads)
        self.batch = None if batch is None else int(batch)
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: no such ONNX model file")
        self.path = path
        try:
            self.session = ort.InferenceSession(
                str(path),
                session_options(self.threads, self.batch),
                providers=providers or ["CPUExecutionProvider"],
            )
        except Exception as e:  # noqa: BLE001 - onnxruntime raises its own types for unreadable files
            raise ValueError(f"{path}: not a loadable ONNX model ({type(e).__name__}: {e})") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        try:
            self.cameras = tuple(json.loads(meta["safemap.cameras"]))
            self.image_size = tuple(json.loads(meta["safemap.image_size"]))
            self.max_missing = json.loads(meta["safemap.max_missing"])
            self.kind = meta["safemap.kind"]
        except KeyError as e:
            raise ValueError(f"{path}: not a safemap-geo export (metadata {e.args[0]} missing)") from None

    def check(self, images: Any, view_mask: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The inputs as (float32 images, bool mask) arrays after the eager model's checks (ValueError)."""
        x = images.detach().cpu().numpy() if isinstance(images, torch.Tensor) else np.asarray(images)
        n, (h, w) = len(self.cameras), self.image_size
        if x.ndim != 5 or x.shape[1:] != (n, 3, h, w):
            raise ValueError(f"images must be (B, N, 3, H, W) = (B, {n}, 3, {h}, {w}), got {x.shape}")
        if not np.issubdtype(x.dtype, np.floating):
            raise ValueError(f"images must be floating point in [0, 1], got {x.dtype}")
        if not np.isfinite(x).all():
            raise ValueError("images contain NaN or inf")
        b = x.shape[0]
        if self.batch is not None and b != self.batch:
            raise ValueError(f"this runner serves batch {self.batch} (batch=None serves any), got {b}")
        if view_mask is None:
            m = np.ones((b, n), dtype=bool)
        else:
            m = (
                view_mask.detach().cpu().numpy()
                if isinstance(view_mask, torch.Tensor)
                else np.asarray(view_mask)
            )
            if m.dtype != np.bool_ or m.shape != (b, n):
                raise ValueError(
                    f"view_mask must be a bool array of shape ({b}, {n}), got {m.dtype} {m.shape}"
                )
        empty = np.flatnonzero(~m.any(1))
        if empty.size:
            raise ValueError(f"all views missing in sample {int(empty[0])} (view_mask has no True entry)")
        most = int((~m).sum(1).max())
        if self.max_missing is not None and most > self.max_missing:
            raise ValueError(
                f"a sample has {most} missing views; this graph reconstructs at most {self.max_missing} "
                "(export with a larger max_missing)"
            )
        return np.ascontiguousarray(x, dtype=np.float32), np.ascontiguousarray(m)

    def __call__(self, images: Any, view_mask: Any = None) -> tuple[np.ndarray, np.ndarray]:
        x, m = self.check(images, view_mask)
        logits, points = self.session.run(list(OUTPUT_NAMES), {INPUT_NAMES[0]: x, INPUT_NAMES[1]: m})
        return logits, points
