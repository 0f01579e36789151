"""``safemap-train``: train a map model with Lightning from the Hydra config ``conf/train.yaml``.

Examples::

    safemap-train experiment=demo
    safemap-train trainer=ddp_cpu                       # Lightning DDP (gloo), 2 CPU processes
    safemap-train hydra.run.dir=runs/x ckpt_path=last   # resume runs/x (fresh when it has no checkpoint)
    safemap-train trainer.fast_dev_run=true             # one batch of train and val, nothing written

The engine is :mod:`safemap_geo.lit.training` (checks, the run-directory lock, exact resume, SIGTERM's exit
status 143); a bad config value is one line, ``error: ...``, and exit status 2.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from safemap_geo.utils.logging import get_logger, route_lightning_logs
from safemap_geo.utils.paths import config_dir

__all__ = ["main"]

log = get_logger("safemap_geo.cli.train")


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Hydra entry point; returns ``cfg.optimized_metric`` for sweepers (None when not logged)."""
    from safemap_geo.cli.errors import user_errors
    from safemap_geo.lit.training import train

    route_lightning_logs()
    log.debug("config:\n%s", OmegaConf.to_yaml(cfg))
    with user_errors():
        result = train(cfg)
    metric = cfg.get("optimized_metric")
    return result["metrics"].get(metric) if metric else None


if __name__ == "__main__":
    main()
