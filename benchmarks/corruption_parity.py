"""Corruption strength vs the reference at the native camera size (not a timing).

For each photometric corruption and severity: SSIM to clean, mean shift and relative high-frequency energy
(``data.corrupt.mapbench.strength``) of (a) the reference (``imagecorruptions`` / MapBench's low light)
applied at the native size and area-resized, (b) ``corrupt(..., resolution="native")``, (c) the default
``corrupt(..., resolution="scaled")``; one draw each (seed 1) on the road-like test view of the parity tests.

    PYTHONPATH=src python benchmarks/corruption_parity.py 900x1600 128x352 [snow,fog]
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import torch

from safemap_geo.data.corrupt.mapbench import SEVERITIES, corrupt, strength


def _reference():
    path = Path(__file__).resolve().parents[1] / "tests" / "data" / "corruption_reference.py"
    spec = importlib.util.spec_from_file_location("corruption_reference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv: list[str]) -> None:
    R = _reference()
    native = tuple(int(v) for v in (argv[0] if argv else "900x1600").split("x"))
    size = tuple(int(v) for v in (argv[1] if len(argv) > 1 else "128x352").split("x"))
    x = R.scene(*size)
    xt = torch.from_numpy(x).permute(2, 0, 1)[None].contiguous()
    print(f"native {native[0]}x{native[1]} -> {size[0]}x{size[1]}")
    print("| corruption | severity | reference SSIM / shift / HF | native | scaled |")
    print("|---|---|---|---|---|")
    names = argv[2].split(",") if len(argv) > 2 else ["brightness", "low_light", "fog", "snow", "motion_blur"]
    for name in names:
        levels = R.LOW_LIGHT_LEVELS if name == "low_light" else R.LEVELS[name]
        for sev, level in zip(SEVERITIES, levels):
            cells = [strength(x, R.at_native(name, x, native, level))]
            for res in ("native", "scaled"):
                out, _ = corrupt(xt, name, sev, seed=1, native_size=native, resolution=res)
                cells.append(strength(x, out[0].permute(1, 2, 0).numpy()))
            fmt = " | ".join(
                f"{c['ssim']:.3f} / {c['mean_shift']:+.3f} / {c['hf_energy']:.2f}" for c in cells
            )
            print(f"| {name} | {sev} | {fmt} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
