"""``safemap-export``: write SynthRoad in a real data set's on-disk format (Hydra config
``conf/export.yaml``).

Examples::

    safemap-export out=/data/synthroad-nuscenes                 # a nuScenes v1.0-mini root
    safemap-export out=DIR train_size=16 val_size=4 image_size=[450,800]
    safemap-export format=av2 rig=argoverse2 out=DIR image_size=[775,1024]   # Argoverse 2 sensor logs
    safemap-export out=DIR split_scheme=disjoint   # scenes named from the disjoint lists

The result reads back with ``safemap-train data=nuscenes data.root=DIR data.version=v1.0-mini
data.train_split=mini_train data.val_split=mini_val data.test_split=mini_val`` (an AV2 export with
``safemap-train data=av2 data.root=DIR``; a ``split_scheme=disjoint`` export with
``data.split_scheme=disjoint`` and the ``train`` / ``val`` splits), and with other toolkits that read the
formats.
"""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig

from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.paths import config_dir

__all__ = ["export", "main"]

log = get_logger("safemap_geo.cli.export")


def export(cfg: DictConfig) -> dict[str, Any]:
    """Export the SynthRoad splits of ``cfg`` (:func:`~safemap_geo.data.real.export.export_synthroad`);
    returns the exporter's summary."""
    from safemap_geo.data.real.export import export_synthroad

    keys = ("train_size", "val_size", "seed", "image_size", "version", "pose_seed", "jpeg_quality")
    keys += ("split_scheme", "sequence_frames")
    options = {k: cfg[k] for k in keys if k in cfg}
    options["rig"] = str(cfg.rig.preset)
    summary = export_synthroad(cfg.get("out"), cfg.format, overwrite=bool(cfg.get("overwrite")), **options)
    if cfg.format == "av2":
        samples = ", ".join(f"{k} {v} logs" for k, v in summary["samples"].items())
        log.info("wrote Argoverse 2 logs at %s: %s", summary["root"], samples)
    else:
        samples = ", ".join(
            f"{k} {v} samples in {len(summary['scenes'][k])} scenes" for k, v in summary["samples"].items()
        )
        log.info("wrote a nuScenes %s root at %s: %s", summary["version"], summary["root"], samples)
    return summary


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="export")
def main(cfg: DictConfig) -> None:
    try:
        export(cfg)
    except ValueError as e:  # a user error: one line, no traceback
        raise SystemExit(f"safemap-export: {e}") from None


if __name__ == "__main__":
    main()
