"""Corruption strength against MapBench's pipeline at the native camera size (not a timing).

MapBench corrupts the native camera image and its loader resizes the written ``uint8`` image bilinearly
(``mmcv.imresize``). Here the road-like test view of the parity tests is rendered at the native size (its
texture included), and its loader resize is the clean view at the model's size. For each corruption and
severity: SSIM to that clean view, mean shift and relative high-frequency energy
(``data.corrupt.mapbench.strength``) of (a) the reference (``imagecorruptions`` / MapBench's low light and
colour quantisation) on the native image, resized as the loader does, (b) ``corrupt(...,
resolution="native")`` and (c) the default ``corrupt(..., resolution="scaled")`` of the clean view, each the
mean over ``draws`` random draws (seed 1, sample indices 0..draws-1; the reference: numpy's global seed
0..draws-1); the last column is |scaled - reference| in SSIM. Camera crash and frame lost: the mean SSIM over
6 views (a dropped view is black) over 2000 draws of MapBench's and this project's view drops.

    PYTHONPATH=src python benchmarks/corruption_parity.py 900x1600 128x352 [snow,fog] [draws]
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import torch

from safemap_geo.data.corrupt.mapbench import (
    SEVERITIES,
    camera_crash_views,
    corrupt,
    frame_lost_mask,
    strength,
)

PHOTOMETRIC = ("brightness", "low_light", "fog", "snow", "motion_blur", "color_quant")
DROPS = ("camera_crash", "frame_lost")


def _reference():
    path = Path(__file__).resolve().parents[1] / "tests" / "data" / "corrupt" / "corruption_reference.py"
    spec = importlib.util.spec_from_file_location("corruption_reference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _mean(stats: list[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.mean([s[k] for s in stats])) for k in stats[0]}


def _fmt(c: dict[str, float]) -> str:
    return f"{c['ssim']:.3f} / {c['mean_shift']:+.3f} / {c['hf_energy']:.2f}"


def _photometric_row(R, name, sev, level, native_img, clean, native, draws) -> str:
    size = clean.shape[:2]
    xt = torch.from_numpy(clean).permute(2, 0, 1)[None].contiguous()
    ref = []
    for k in range(draws):
        np.random.seed(k)  # the reference draws from numpy's global stream
        ref.append(strength(clean, R.from_native(name, native_img, size, level)))
    cells = [_mean(ref)]
    for res in ("native", "scaled"):
        outs = [
            corrupt(xt, name, sev, seed=1, index=k, native_size=native, resolution=res)[0]
            for k in range(draws)
        ]
        cells.append(_mean([strength(clean, o[0].permute(1, 2, 0).numpy()) for o in outs]))
    gap = abs(cells[2]["ssim"] - cells[0]["ssim"])
    return f"| {name} | {sev} | " + " | ".join(_fmt(c) for c in cells) + f" | {gap:.3f} |"


def _drop_row(name, sev, black_ssim, n=2000) -> str:
    """Mean per-view SSIM over ``n`` draws: MapBench's (legacy global-stream draws) vs this project's."""
    k = (2, 4, 5)[SEVERITIES.index(sev)]
    legacy = np.random.RandomState(0)
    if name == "camera_crash":
        ref = [len(set(legacy.choice(6, size=k))) / 6 for _ in range(n)]
        ours = [len(camera_crash_views(6, sev, seed=s)) / 6 for s in range(n)]
    else:
        ref = [float(np.mean(legacy.rand(6) < k / 6)) for _ in range(n)]
        ours = [float((~frame_lost_mask(6, sev, seed=0, index=i)).float().mean()) for i in range(n)]
    a, b = (1 - np.mean(ref) * (1 - black_ssim), 1 - np.mean(ours) * (1 - black_ssim))
    return f"| {name} | {sev} | {a:.3f} | - | {b:.3f} | {abs(a - b):.3f} |"


def main(argv: list[str]) -> None:
    R = _reference()
    native = tuple(int(v) for v in (argv[0] if argv else "900x1600").split("x"))
    size = tuple(int(v) for v in (argv[1] if len(argv) > 1 else "128x352").split("x"))
    names = argv[2].split(",") if len(argv) > 2 else [*PHOTOMETRIC, *DROPS]
    draws = int(argv[3]) if len(argv) > 3 else 2
    native_img = R.scene(*native)
    clean = R.loader_resize(native_img, size)
    black_ssim = strength(clean, np.zeros_like(clean))["ssim"]
    print(f"native {native[0]}x{native[1]} -> {size[0]}x{size[1]}, {draws} draws")
    print("| corruption | severity | reference SSIM / shift / HF | native | scaled | SSIM gap scaled |")
    print("|---|---|---|---|---|---|")
    for name in names:
        for sev, level in zip(SEVERITIES, R.LEVELS.get(name, (0, 0, 0))):
            if name in DROPS:
                print(_drop_row(name, sev, black_ssim), flush=True)
            else:
                print(_photometric_row(R, name, sev, level, native_img, clean, native, draws), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
