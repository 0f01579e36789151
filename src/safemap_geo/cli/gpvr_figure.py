"""Draw G-PVR's reference points (image-space vs ray-space Gaussian) over the panorama of a missing camera.

    python -m safemap_geo.cli.gpvr_figure --missing CAM_FRONT --out runs/demo/gpvr_reference_points.png

The figure is :func:`safemap_geo.lit.gpvr_figure.reference_point_figure`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="safemap-gpvr-figure", description=__doc__.splitlines()[0])
    parser.add_argument("--missing", default="CAM_FRONT")
    parser.add_argument("--out", default="runs/demo/gpvr_reference_points.png")
    parser.add_argument(
        "--image-size", type=int, nargs=2, default=None, metavar=("H", "W"), help="default: SynthRoad's"
    )
    args = parser.parse_args(argv)
    from safemap_geo.cli.errors import user_errors
    from safemap_geo.lit.gpvr_figure import reference_point_figure

    with user_errors():
        size = {} if args.image_size is None else {"image_size": tuple(args.image_size)}
        fig = reference_point_figure(args.missing, **size)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
