"""``safemap-check-data``: what a nuScenes or Argoverse 2 root lacks, one line per problem.

Takes the training overrides that choose the data::

    safemap-check-data data=nuscenes data.root=/data/nuscenes
    safemap-check-data data=nuscenes data.root=/data/nuscenes data.version=v1.0-mini \
        data.train_split=mini_train data.val_split=mini_val data.test_split=mini_val
    safemap-check-data data=av2 data.root=/data/av2/sensor
    safemap-check-data data=av2 data.root=/data/av2/sensor data.split_scheme=disjoint
    safemap-check-data data=nuscenes data.root=/data/nuscenes data.lidar_depth=true   (LiDAR files too)

Exit status 0 when the root has everything the run's splits need, 1 when something is missing (each
problem printed), 2 for a usage error. The layout: docs/datasets.md.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

__all__ = ["main"]


def _problems(data) -> list[str] | None:
    """The layout problems of the data config's root; None when the data needs no root (SynthRoad)."""
    from safemap_geo.data.real.check import check_av2_root, check_nuscenes_root
    from safemap_geo.data.real.splits import check_split_scheme

    target = str(data.get("_target_", ""))
    splits = [str(data[k]) for k in ("train_split", "val_split", "test_split") if data.get(k) is not None]
    splits = list(dict.fromkeys(splits))
    lidar = bool(data.get("lidar_depth", False))
    if target.endswith("NuScenesDataModule"):
        scheme = check_split_scheme(str(data.split_scheme))
        return check_nuscenes_root(data.root, str(data.version), splits, scheme, lidar)
    if target.endswith("Argoverse2DataModule"):
        return check_av2_root(data.root, splits, check_split_scheme(str(data.split_scheme)), lidar)
    return None


def main(argv: Sequence[str] | None = None) -> int:
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from safemap_geo.utils.paths import config_dir

    overrides = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in overrides):
        print(__doc__)
        return 0
    try:
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            data = compose("train", overrides=overrides).data
        if data.get("root") in (None, "???"):
            raise ValueError("data.root is required: safemap-check-data data=nuscenes data.root=<root>")
        problems = _problems(data)
    except (HydraException, OmegaConfBaseException, ValueError) as e:
        print(f"error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    if problems is None:
        print(f"{data._target_}: nothing to check (the data is rendered, not read from a root)")
        return 0
    for line in problems:
        print(line)
    print(f"{data.root}: {'ok' if not problems else f'{len(problems)} problem(s)'}")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
