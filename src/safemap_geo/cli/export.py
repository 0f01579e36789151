"""``safemap-export``: write SynthRoad in a real data set's on-disk format (Hydra config
``conf/export.yaml``).

Examples::

    safemap-export out=/data/synthroad-nuscenes                 # a nuScenes v1.0-mini root
    safemap-export out=DIR train_size=16 val_size=4 image_size=[450,800]
    safemap-export format=av2 rig=argoverse2 out=DIR image_size=[775,1024]   # Argoverse 2 sensor logs

The result reads back with ``safemap-train data=nuscenes data.root=DIR data.version=v1.0-mini
data.train_split=mini_train data.val_split=mini_val data.test_split=mini_val`` (an AV2 export with
``safemap-train data=av2 data.root=DIR``), and with other toolkits that read the formats.
"""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig

from safemap_geo.utils.logging import get_logger
from safemap_geo.utils.paths import config_dir

__all__ = ["export", "main"]

log = get_logger("safemap_geo.cli.export")
FORMATS = ("nuscenes", "av2")


def export(cfg: DictConfig) -> dict[str, Any]:
    """Export the SynthRoad splits of ``cfg``; returns the exporter's summary."""
    from safemap_geo.data import SynthRoad

    if cfg.get("out") in (None, "", "???"):
        raise ValueError("out is required: safemap-export out=<root to write>")
    if cfg.format not in FORMATS:
        raise ValueError(f"format must be one of {list(FORMATS)}, got {cfg.format!r}")
    size = tuple(int(v) for v in cfg.image_size)
    datasets = {}
    for split in ("train", "val"):
        n = int(cfg.get(f"{split}_size") or 0)
        if n < 0:
            raise ValueError(f"{split}_size must be >= 0, got {n}")
        if n:
            datasets[split] = SynthRoad(split, n, seed=int(cfg.seed), rig=str(cfg.rig), image_size=size)
    if not datasets:
        raise ValueError("nothing to export: train_size and val_size are both 0")
    if cfg.format == "av2":
        from safemap_geo.data.real.export_av2 import export_av2

        summary = export_av2(
            str(cfg.out),
            datasets,
            seed=int(cfg.pose_seed),
            jpeg_quality=int(cfg.jpeg_quality),
            overwrite=bool(cfg.overwrite),
        )
        log.info(
            "wrote Argoverse 2 logs at %s: %s",
            summary["root"],
            ", ".join(f"{k} {v} logs" for k, v in summary["samples"].items()),
        )
        return summary
    from safemap_geo.data.real.export_nuscenes import export_nuscenes

    summary = export_nuscenes(
        str(cfg.out),
        datasets,
        version=str(cfg.version),
        seed=int(cfg.pose_seed),
        jpeg_quality=int(cfg.jpeg_quality),
        overwrite=bool(cfg.overwrite),
    )
    log.info(
        "wrote a nuScenes %s root at %s: %s",
        summary["version"],
        summary["root"],
        ", ".join(
            f"{k} {v} samples in {len(summary['scenes'][k])} scenes" for k, v in summary["samples"].items()
        ),
    )
    return summary


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="export")
def main(cfg: DictConfig) -> None:
    try:
        export(cfg)
    except ValueError as e:  # a user error: one line, no traceback
        raise SystemExit(f"safemap-export: {e}") from None


if __name__ == "__main__":
    main()
