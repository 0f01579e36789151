"""``safemap-eval``: benchmark a checkpoint under evaluation conditions; write report.json/md/csv and PNGs.

Examples::

    safemap-eval ckpt_path=runs/train/<run>                       # best.ckpt (else last.ckpt), test split
    safemap-eval ckpt_path=runs/train/<run> split=val             # the validation split (what selection used)
    safemap-eval ckpt_path=runs/x/checkpoints/last.ckpt eval.conditions=[full,missing,random,corruption]
    safemap-eval ckpt_path=runs/demo/baseline hydra.run.dir=runs/demo   # add rows to runs/demo/report.json

The engine is :mod:`safemap_geo.lit.evaluation` (what is rebuilt from the checkpoint, what is trusted, what
each report row names); this is its command-line face over ``conf/eval.yaml``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from safemap_geo.utils.logging import route_lightning_logs
from safemap_geo.utils.paths import config_dir

__all__ = ["main"]


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="eval")
def main(cfg: DictConfig) -> None:
    from safemap_geo.cli.errors import user_errors
    from safemap_geo.lit.evaluation import evaluate

    route_lightning_logs()
    with user_errors():
        evaluate(cfg)


if __name__ == "__main__":
    main()
