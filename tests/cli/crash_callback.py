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


class SigtermAtStep(pl.Callback):
    """Sends SIGTERM to its own process at a step, like a scheduler preempting the job."""

    def __init__(self, step: int) -> None:
        self.step = int(step)
        self.sent = False

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step >= self.step and not self.sent:
            import signal

            self.sent = True
            os.kill(os.getpid(), signal.SIGTERM)


class NanLossAtStep(pl.Callback):
    """Makes the point loss of optimiser step ``step + 1`` NaN (like a diverging batch), through a forward
    hook."""

    def __init__(self, step: int) -> None:
        self.step = int(step)
        self.handle = None

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step == self.step:

            def poison(module, args, losses):
                nan = losses["loss_pts"] * float("nan")
                return {**losses, "loss_pts": nan, "loss": losses["loss"] + nan}

            self.handle = pl_module.criterion.register_forward_hook(poison)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.handle is not None:
            self.handle.remove()
            self.handle = None
