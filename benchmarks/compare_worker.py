"""Worker of ``benchmarks/compare.py``: one benchmark of the tree it is started in (its ``src`` on
PYTHONPATH).

    python benchmarks/compare_worker.py {train|render|eval} '<options json>'   # cwd: the tree's root

Reads commands from stdin, one per line: ``setup`` (build and warm up, reply ``setup_s``), ``run`` (one timed
block, reply ``seconds`` and ``cpu_seconds``, the process CPU time, per unit), ``quit``. Replies are single
lines ``@@<json>`` on stdout; everything else the code prints goes to stderr. Only public APIs that every
compared revision has are used: Hydra's compose API on ``conf/`` with ``experiment=demo``,
``build_lit_module``, the data module, ``run_benchmark``.
"""

from __future__ import annotations

import atexit
import json
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

REPLY = sys.stdout
sys.stdout = sys.stderr


def reply(obj: dict) -> None:
    REPLY.write("@@" + json.dumps(obj) + "\n")
    REPLY.flush()


CACHE = tempfile.mkdtemp(
    prefix="safemap-compare-"
)  # a sample cache, when a revision's demo uses one, starts empty
atexit.register(shutil.rmtree, CACHE, True)


def demo_config(overrides: list[str]) -> Any:
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(Path.cwd() / "conf"), version_base="1.3"):
        return compose(
            config_name="train", overrides=["experiment=demo", f"paths.cache_dir={CACHE}", *overrides]
        )


class TrainBench:
    """Lightning-module training steps at the demo configuration on one fixed batch."""

    def __init__(self, options: dict) -> None:
        self.steps = int(options["train_steps"])

    def setup(self) -> str:
        import torch
        from hydra.utils import instantiate

        from safemap_geo.lit.builders import build_lit_module

        cfg = demo_config(["data.train_size=8"])
        torch.manual_seed(0)
        self.lit = build_lit_module(cfg, save_config=False)
        configure = getattr(self.lit, "configure_model", None)
        if configure is not None:  # where a revision may compile or convert its model
            configure()
        self.lit.train()
        dm = instantiate(cfg.data)
        dm.setup("fit")
        self.batch = next(iter(dm.train_dataloader()))
        opt = self.lit.configure_optimizers()
        self.optimizer = opt["optimizer"] if isinstance(opt, dict) else opt
        self.params = [p for g in self.optimizer.param_groups for p in g["params"]]
        self.i = 0
        for _ in range(3):  # warm-up (and compilation, where a revision compiles)
            self._step()
        return (
            f"batch {cfg.data.batch_size}, image {list(cfg.data.image_size)}, torch threads "
            f"{torch.get_num_threads()}"
        )

    def _step(self) -> None:
        import torch

        loss = self.lit.training_step(self.batch, self.i)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, 35.0)
        self.optimizer.step()
        self.i += 1

    def run(self) -> float:
        t0 = time.perf_counter()
        for _ in range(self.steps):
            self._step()
        return (time.perf_counter() - t0) / self.steps, self.steps


class RenderBench:
    """Training samples of the demo's data set, new indices every block, in this process."""

    def __init__(self, options: dict) -> None:
        self.n = int(options["render_samples"])

    def setup(self) -> str:
        from hydra.utils import instantiate

        cfg = demo_config(["data.train_size=100000"])
        dm = instantiate(cfg.data)
        dm.setup("fit")
        self.ds = dm.dataset("train")
        for i in range(99990, 100000):  # warm-up: textures, per-rig maps
            self.ds[i]
        self.next = 0
        return f"image {list(cfg.data.image_size)}"

    def run(self) -> float:
        t0 = time.perf_counter()
        for i in range(self.next, self.next + self.n):
            self.ds[i]
        self.next += self.n
        return (time.perf_counter() - t0) / self.n, self.n


class EvalBench:
    """One model over the demo's 7 conditions on a fresh validation loader (rendering and scoring
    included)."""

    def __init__(self, options: dict) -> None:
        self.scenes = int(options["eval_scenes"])

    def setup(self) -> str:
        import torch
        from hydra.utils import instantiate

        from safemap_geo.lit.conditions import expand_conditions

        self.cfg = demo_config([f"data.val_size={self.scenes}", "data.train_size=8"])
        torch.manual_seed(0)
        self.model = instantiate(self.cfg.model).eval()
        self.grid = instantiate(self.cfg.grid)
        self.rig = instantiate(self.cfg.rig)
        self.conditions = expand_conditions(["full", "missing"], self.rig.names)
        self.run()  # warm-up
        return f"{self.scenes} scenes x {len(self.conditions)} conditions"

    def run(self) -> float:
        from hydra.utils import instantiate

        from safemap_geo.lit.benchmark import run_benchmark

        t0 = time.perf_counter()
        dm = instantiate(self.cfg.data)
        dm.setup("validate")
        run_benchmark(self.model, dm.val_dataloader(), self.conditions, self.rig.names, self.grid, seed=0)
        return time.perf_counter() - t0, 1


BENCHES = {"train": TrainBench, "render": RenderBench, "eval": EvalBench}


def main() -> int:
    kind, options = sys.argv[1], json.loads(sys.argv[2])
    warnings.filterwarnings("ignore")
    import logging

    logging.disable(logging.WARNING)
    bench = BENCHES[kind](options)
    for line in sys.stdin:
        command = line.strip()
        if command == "setup":
            t0 = time.perf_counter()
            detail = bench.setup()
            reply({"setup_s": time.perf_counter() - t0, "detail": detail})
        elif command == "run":
            c0 = time.process_time()
            seconds, units = bench.run()
            reply({"seconds": seconds, "cpu_seconds": (time.process_time() - c0) / units})
        elif command == "quit":
            reply({})
            return 0
        else:
            reply({"error": f"unknown command {command!r}"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
