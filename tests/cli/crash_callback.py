"""A callback that kills the process (no cleanup, like a crash or SIGKILL) once training passes a step.

Used by the resume test through ``+callbacks.crash._target_=crash_callback.CrashAfterStep`` with this folder
on PYTHONPATH.
"""

import os

import lightning.pytorch as pl


class CrashAfterStep(pl.Callback):
    def __init__(self, step: int) -> None:
        self.step = int(step)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step >= self.step:
            os._exit(17)


class KillAfterStep(pl.Callback):
    """Sends SIGKILL to its own process once training passes a step (nothing runs after it)."""

    def __init__(self, step: int) -> None:
        self.step = int(step)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step >= self.step:
            import signal

            os.kill(os.getpid(), signal.SIGKILL)
