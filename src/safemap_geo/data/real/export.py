"""SynthRoad written in a real data set's on-disk format: the splits rendered, then the format's exporter
(:func:`~safemap_geo.data.real.export_nuscenes.export_nuscenes`,
:func:`~safemap_geo.data.real.export_av2.export_av2`)."""

from __future__ import annotations

from typing import Any

__all__ = ["EXPORT_FORMATS", "export_synthroad"]

EXPORT_FORMATS: tuple[str, ...] = ("nuscenes", "av2")


def export_synthroad(
    out: str,
    fmt: str = "nuscenes",
    *,
    train_size: int = 8,
    val_size: int = 2,
    seed: int = 0,
    rig: str = "nuscenes",
    image_size: tuple[int, int] = (900, 1600),
    version: str = "v1.0-mini",
    pose_seed: int = 0,
    jpeg_quality: int = 95,
    overwrite: bool = False,
    split_scheme: str = "official",
    sequence_frames: int = 0,
) -> dict[str, Any]:
    """Render SynthRoad's ``train`` / ``val`` splits (``seed``, ``rig`` at ``image_size``) and write them at
    ``out`` as a nuScenes root (``fmt="nuscenes"``, ``version``) or Argoverse 2 sensor logs (``"av2"``),
    the scenes / logs named from the lists of ``split_scheme`` (``official`` or ``disjoint``); with
    ``sequence_frames`` T > 0 each sample is written as T + 1 consecutive key frames of one map (SynthRoad
    sequences, :mod:`~safemap_geo.data.real.export_frames`); returns the exporter's summary (``root``,
    ``samples`` per split, ...).

    Raises:
        ValueError: no ``out``, an unknown format, a negative size or frame count, or nothing to export.
    """
    from safemap_geo.data.real.splits import check_split_scheme
    from safemap_geo.data.synthroad.dataset import SynthRoad

    if out in (None, "", "???"):
        raise ValueError("out is required: the root to write")
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format must be one of {list(EXPORT_FORMATS)}, got {fmt!r}")
    from safemap_geo.data.synthroad.sequence import SynthRoadSequence

    size = tuple(int(v) for v in image_size)
    if int(sequence_frames) < 0:
        raise ValueError(f"sequence_frames must be >= 0, got {sequence_frames}")
    extra = {"frames": int(sequence_frames)} if int(sequence_frames) else {}
    cls = SynthRoadSequence if extra else SynthRoad
    datasets = {}
    for split, n in (("train", int(train_size or 0)), ("val", int(val_size or 0))):
        if n < 0:
            raise ValueError(f"{split}_size must be >= 0, got {n}")
        if n:
            datasets[split] = cls(split, n, seed=int(seed), rig=str(rig), image_size=size, **extra)
    if not datasets:
        raise ValueError("nothing to export: train_size and val_size are both 0")
    options = {"seed": int(pose_seed), "jpeg_quality": int(jpeg_quality), "overwrite": bool(overwrite)}
    options["split_scheme"] = check_split_scheme(str(split_scheme))
    if fmt == "av2":
        from safemap_geo.data.real.export_av2 import export_av2

        return export_av2(str(out), datasets, **options)
    from safemap_geo.data.real.export_nuscenes import export_nuscenes

    return export_nuscenes(str(out), datasets, version=str(version), **options)
