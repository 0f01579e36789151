# safemap-export-onnx: export a safemap-train checkpoint (baseline or SafeMap) to ONNX for onnxruntime.
#   safemap-export-onnx ckpt_path=runs/train/<run> out=model.onnx
#   safemap-export-onnx ckpt_path=runs/x/checkpoints/last.ckpt out=safemap.onnx max_missing=1
# Inputs images (B, N, 3, H, W) float in [0, 1] and view_mask (B, N) bool (False = camera missing);
# outputs pred_logits (B, V, C) and pred_points (B, V, P, 2) normalised to the map window. The batch axis is
# dynamic; the rig (camera order, image size) is the checkpoint's and is stored in the model's metadata.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - optional local: default

task_name: export_onnx
# a .ckpt file or a run directory (its checkpoints/best.ckpt, else last.ckpt); required
ckpt_path: ???
# the .onnx file to write
out: model.onnx
# SafeMap: missing views reconstructed per sample (the graph's G-PVR cost); null = every view but one, so any
# mask with an available view is served. A smaller value gives a faster graph that refuses larger masks.
max_missing: null
# dynamo (torch.export, the maintained exporter) | torchscript (the tracing exporter: several times faster
# to export; the same graph)
exporter: dynamo
opset: 18
# after export: onnxruntime vs eager PyTorch on random images with 0, 1 and 2 views missing; fail above tol
check: true
tol: 1.0e-4
seed: 0
# after export: eager PyTorch and onnxruntime timed side by side on this machine (batch 1, one view missing,
# interleaved rounds, medians); the ratio eager / onnxruntime is logged and written to <out>.speed.json
speed:
  enabled: true
  threads: 1
  repeats: 20
