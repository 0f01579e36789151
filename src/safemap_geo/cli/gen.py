"""``safemap-gen``: render a SynthRoad gallery and a MapBench corruption gallery (Hydra config
``conf/gen.yaml``).

Examples::

    safemap-gen                                   # 4 val samples -> <run dir>/gallery.png, corruptions.png
    safemap-gen num_samples=8 out_dir=outputs/gallery
    safemap-gen corruptions=[fog,snow] severities=[hard] image_size=[128,224]
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.paths import config_dir

__all__ = ["main", "generate"]

log = get_logger("safemap_geo.cli.gen")


def _out_dir(cfg: DictConfig) -> Path:
    if cfg.get("out_dir"):
        return Path(str(cfg.out_dir))
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except ValueError:  # not under @hydra.main
        return Path("outputs/gen")


def generate(cfg: DictConfig) -> dict[str, Any]:
    """Render the galleries of ``cfg``; returns ``{"gallery": path | None, "corruptions": path | None}``."""
    import matplotlib.pyplot as plt

    from safemap_geo.data import SynthRoad
    from safemap_geo.data.corrupt.mapbench import CORRUPTIONS, SEVERITIES, check_corruption, corrupt
    from safemap_geo.viz import corruption_gallery, sample_gallery

    num, start = int(cfg.num_samples), int(cfg.start_index)
    if num < 1 or start < 0:
        raise ValueError(f"num_samples must be >= 1 and start_index >= 0, got {num} and {start}")
    ci = int(cfg.corruption_index)
    size = max(start + num, ci + 1)
    ds = SynthRoad(
        str(cfg.split),
        size,
        seed=int(cfg.seed),
        rig=str(cfg.rig.preset),
        image_size=tuple(int(v) for v in cfg.image_size),
        occluders=bool(cfg.occluders),
        texture_strength=float(cfg.texture_strength),
        lighting_jitter=float(cfg.lighting_jitter),
    )
    out = _out_dir(cfg)
    out.mkdir(parents=True, exist_ok=True)
    dpi = int(cfg.dpi)
    result: dict[str, Any] = {"gallery": None, "corruptions": None}
    if cfg.gallery:
        samples = [ds[i] for i in range(start, start + num)]
        fig = sample_gallery(samples, ds.rig, out / "gallery.png", dpi=dpi)
        plt.close(fig)
        result["gallery"] = out / "gallery.png"
        log.info("wrote %s (%d samples of %s)", result["gallery"], num, cfg.split)
    if cfg.corruption_gallery:
        names = list(cfg.corruptions) if cfg.get("corruptions") else list(CORRUPTIONS)
        sevs = list(cfg.severities) if cfg.get("severities") else list(SEVERITIES)
        for n in names:
            for s in sevs:
                check_corruption(str(n), str(s))
        clean = ds[ci]["images"]
        from safemap_geo.lit.factories import native_image_size

        native = native_image_size(str(cfg.rig.preset))
        results = {
            (str(n), str(s)): corrupt(
                clean,
                str(n),
                str(s),
                seed=int(cfg.corruption_seed),
                index=ci,
                split=str(cfg.split),
                protocol=str(cfg.corruption_protocol),
                native_size=native,
                resolution=str(cfg.corruption_resolution),
            )
            for n in names
            for s in sevs
        }
        fig = corruption_gallery(results, ds.rig, clean=clean, path=out / "corruptions.png", dpi=dpi)
        plt.close(fig)
        result["corruptions"] = out / "corruptions.png"
        log.info("wrote %s (%d corruptions x %d severities)", result["corruptions"], len(names), len(sevs))
    return result


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="gen")
def main(cfg: DictConfig) -> None:
    from safemap_geo.cli.errors import user_errors

    log.debug("config:\n%s", OmegaConf.to_yaml(cfg))
    with user_errors():
        generate(cfg)


if __name__ == "__main__":
    main()
