"""The outer training loop every stage shares (VAE levels, diffusion), kept in one place.

`TrainLoop.run` walks epochs -> batches and owns what is not specific to a model: the step and
batch counters and the training clock in `task.state`, the warm-up + cosine lr
(`core.train.common.lr_at` over `state["schedule_steps"]`), the time/step limits (all DDP ranks
stop at the same step), checkpoints every `checkpoint_minutes` and at every epoch end, the epoch
means of the loss terms, validation, the history records, early stopping on a patience counter,
the progress/epoch/stop log lines and the export of final/ (at epoch ends, at most every
`export_minutes`, and once at the end).

A stage hands it a task object (`TrainTask`); resuming is the task's constructor loading a
checkpoint (`resume_checkpoint`) into the same model, optimizer and `state` — the loop reads the
position from `state`, so a resumed run replays the interrupted one step for step.
"""
from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

import torch
import torch.distributed as dist

from core.train.common import find_checkpoint, load_checkpoint, lr_at, save_checkpoint

_log = logging.getLogger(__name__)


class TrainTask(Protocol):
    """What a stage provides to `TrainLoop`.

    `state` is the dict its `save()` checkpoints; the loop keeps "epoch", "batch" (next batch of
    the epoch), "step", "train_seconds", "history", "epoch_sums" (running sums of the unfinished
    epoch) and "schedule_steps" in it, and the early-stop keys. `tcfg` holds lr, warmup_steps,
    lr_schedule, lr_min, schedule_steps, epochs, checkpoint_minutes, log_every, export_minutes."""

    state: dict
    tcfg: Any
    opt: torch.optim.Optimizer
    device: Any

    def epoch_batches(self, epoch: int) -> list: ...          # this rank's batches of `epoch`, in order
    def train_step(self, idx, epoch: int, batch: int) -> dict[str, float]: ...  # one optimizer step
    def validate(self) -> dict[str, float]: ...                # {} without validation data
    def format_epoch(self, rec: dict, lr: float) -> str: ...   # the epoch's log line
    def save(self) -> None: ...                                # checkpoint (every rank calls it)
    # Optional: `epoch_done(rec)` is called with each finished epoch's record before its log line
    # and checkpoint, so what it keeps in `state` (e.g. the best epoch) is checkpointed with it.
    def export(self, final: bool = True) -> dict: ...          # write final/; returns its metrics
    def log(self, msg: str) -> None: ...


@dataclass(frozen=True)
class EarlyStop:
    """Stop after `patience` epochs whose val[`metric`] (lower is better) did not beat the best.
    `best_key` / `count_key` name the state keys of the best value and of the epochs without
    progress (each stage's checkpoints keep their own names)."""
    patience: int
    metric: str
    best_key: str
    what: str                 # for the log line, e.g. "val loss"
    fmt: str = "{:.4f}"       # how the best value is printed
    count_key: str = "bad_epochs"


# --------------------------------------------------------------------------- processes / logging

def dist_info() -> tuple[int, int, int]:
    """(rank, world size, local rank) from torchrun's environment (one process without it)."""
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)), int(os.environ.get("LOCAL_RANK", 0))


def stop_together(local: bool, device) -> bool:
    """True on every rank when any rank asks to stop (their clocks differ; the steps must not)."""
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
        return local
    flag = torch.tensor([1.0 if local else 0.0], device=device)
    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
    return bool(flag.item() > 0)


class RunLog:
    """A stage's log: rank 0 echoes each line (to the core.train.loop logger by default, which the
    command lines show on stdout) and appends it to `path`."""

    def __init__(self, path: str | os.PathLike, rank: int = 0, echo: Callable[[str], None] | None = None):
        self.path, self.rank = Path(path), rank
        self.echo = echo or _log.info

    def __call__(self, msg: str) -> None:
        if self.rank != 0:
            return
        self.echo(msg)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as f:
            f.write(msg + "\n")


# --------------------------------------------------------------------------- checkpoints

def resume_checkpoint(ckpt_dir: str | os.PathLike, *, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                      map_location="cpu") -> dict:
    """Load model, optimizer and RNG states for --resume; return the checkpoint's JSON state."""
    if find_checkpoint(ckpt_dir) is None:
        raise FileNotFoundError(f"--resume: no checkpoint in {ckpt_dir}; run without --resume to start")
    return load_checkpoint(ckpt_dir, model=model, optimizer=optimizer, map_location=map_location)


def save_on_rank0(ckpt_dir: str | os.PathLike, *, rank: int, world: int, **kw) -> None:
    """Rank 0 writes the checkpoint (`common.save_checkpoint(**kw)`); every rank waits for it."""
    if rank == 0:
        save_checkpoint(ckpt_dir, **kw)
    if world > 1:
        dist.barrier()


# --------------------------------------------------------------------------- the loop

class TrainLoop:
    """Drives one `TrainTask`; `name` prefixes the loop's own log lines ("[vae/motion] ...")."""

    def __init__(self, task: TrainTask, *, name: str, early_stop: EarlyStop | None = None):
        self.task, self.name, self.early_stop = task, name, early_stop
        self.step_losses: list[dict[str, float]] = []   # every step's terms in this process (not checkpointed)

    def lr(self, step: int) -> float:
        cfg, restart = self.task.tcfg, self.task.state.get("restart")
        if restart and step >= restart["start"]:
            return lr_at(cfg, step - restart["start"], restart["end"] - restart["start"], peak=restart["lr"])
        return lr_at(cfg, step, self.task.state.get("schedule_steps", 0))

    def run(self, epochs: int | None = None, max_minutes: float | None = None,
            max_steps: int | None = None, restart_lr: float | None = None) -> dict:
        """Train until `epochs` (absolute count), `max_steps` (absolute) or `max_minutes` of this
        call, or an early stop; then checkpoint and return `task.export(final=True)`.
        `restart_lr`: continue a finished schedule with a warm restart (see `_restart`)."""
        task, st, cfg = self.task, self.task.state, self.task.tcfg
        epochs = cfg.epochs if epochs is None else epochs
        if not st.get("schedule_steps"):   # fixed once known, so a resume replays the same cosine
            st["schedule_steps"] = int(cfg.schedule_steps or max_steps or 0)
        if restart_lr is not None:
            self._restart(float(restart_lr), max_steps)
        if max_steps is not None and st["step"] >= max_steps:
            # a finished stage run again (the recipe re-run): no extra step, final/ rewritten as it is
            task.log(f"[{self.name}] already at step {st['step']} (limit {max_steps}): nothing to train")
            return task.export(final=True)
        log_every = getattr(cfg, "log_every", 0)
        export_minutes = getattr(cfg, "export_minutes", 0.0)
        t_start = last_ckpt = last_export = time.monotonic()
        seconds0 = st["train_seconds"]
        reason = None   # why the run stops before `epochs`
        while st["epoch"] < epochs and reason is None:
            epoch = st["epoch"]
            batches = task.epoch_batches(epoch)
            sums = st.setdefault("epoch_sums", {})
            while st["batch"] < len(batches):
                b = st["batch"]
                lr = self.lr(st["step"])
                for g in task.opt.param_groups:
                    g["lr"] = lr
                terms = task.train_step(batches[b], epoch, b)
                self.step_losses.append(terms)
                for k, v in terms.items():
                    sums[k] = sums.get(k, 0.0) + v
                sums["n"] = sums.get("n", 0) + 1
                st["batch"] += 1
                st["step"] += 1
                now = time.monotonic()
                st["train_seconds"] = seconds0 + now - t_start
                if log_every and st["step"] % log_every == 0:
                    self._log_progress(epoch, b, len(batches), log_every)
                out_of_time = max_minutes is not None and now - t_start >= max_minutes * 60
                out_of_steps = max_steps is not None and st["step"] >= max_steps
                if stop_together(out_of_time or out_of_steps, task.device):
                    reason = ("step limit" if out_of_steps else "time limit" if out_of_time
                              else "another rank's limit")
                    break   # mid-epoch: the checkpoint below records the position
                if now - last_ckpt >= cfg.checkpoint_minutes * 60:
                    task.save()
                    last_ckpt = now
            if st["batch"] >= len(batches):
                if self._end_epoch(epoch, sums) and reason is None:
                    reason = "early stop"
                task.save()
                last_ckpt = time.monotonic()
                if reason is None and time.monotonic() - last_export >= export_minutes * 60:
                    task.export(final=False)
                    last_export = time.monotonic()
        if reason is not None:
            task.log(f"[{self.name}] stopped at epoch {st['epoch']} batch {st['batch']} step {st['step']} ({reason})")
            task.save()
        return task.export(final=True)

    def _restart(self, lr: float, max_steps: int | None) -> None:
        """A new warm-up + cosine from the current step to `max_steps`, peaking at `lr`. Kept in the
        state, so resuming again with the same arguments replays it; the early stop starts afresh,
        because the val loss rises for a while after the lr does."""
        st = self.task.state
        old = st.get("restart")
        if old and old["lr"] == lr and old["end"] == max_steps and old["start"] <= st["step"]:
            return  # the same restart, resumed (or already finished)
        if max_steps is None or max_steps <= st["step"]:
            raise ValueError(f"a warm restart (--restart-lr) needs --max-steps beyond the checkpoint's step {st['step']}")
        if not lr > 0:
            raise ValueError(f"--restart-lr must be a positive learning rate, got {lr}")
        st["restart"] = {"start": st["step"], "end": int(max_steps), "lr": lr}
        if self.early_stop is not None:
            st.pop(self.early_stop.best_key, None)
            st[self.early_stop.count_key] = 0
        self.task.log(f"[{self.name}] warm restart at step {st['step']}: lr up to {lr:.2e}, cosine to step {max_steps}")

    def _log_progress(self, epoch: int, b: int, n_batches: int, log_every: int) -> None:
        st = self.task.state
        recent = self.step_losses[-log_every:]
        avg = {k: sum(r[k] for r in recent) / len(recent) for k in recent[0]}
        self.task.log(f"  step {st['step']} epoch {epoch} batch {b + 1}/{n_batches} {st['train_seconds']:.0f}s "
                      f"lr={self.lr(st['step']):.2e} | " + " ".join(f"{k}={v:.4f}" for k, v in avg.items()))

    def _end_epoch(self, epoch: int, sums: dict) -> bool:
        """Epoch means + validation into the history, the epoch line; True = stop early."""
        st = self.task.state
        n = max(sums.pop("n", 1), 1)
        rec = {"epoch": epoch + 1, "step": st["step"], "seconds": round(st["train_seconds"], 1),
               "train": {k: v / n for k, v in sums.items()}, "val": self.task.validate()}
        st["history"].append(rec)
        st.update(epoch=epoch + 1, batch=0, epoch_sums={})
        done = getattr(self.task, "epoch_done", None)
        if done is not None:
            done(rec)
        self.task.log(self.task.format_epoch(rec, self.lr(st["step"])))
        return self._no_progress(rec["val"])

    def _no_progress(self, val: dict) -> bool:
        es, st = self.early_stop, self.task.state
        if es is None or es.patience <= 0 or not val:
            return False
        restart = st.get("restart")
        if restart and st["step"] < (restart["start"] + restart["end"]) / 2:
            # A warm restart's lr climbs, so its val loss rises for a while (a VAE_s restart was
            # stopped 785 steps into a 5,000-step one): judged from the restart's midpoint on.
            st.pop(es.best_key, None)
            st[es.count_key] = 0
            return False
        best = st.get(es.best_key)
        if best is None or val[es.metric] < best:
            st.update({es.best_key: val[es.metric], es.count_key: 0})
            return False
        st[es.count_key] = st.get(es.count_key, 0) + 1
        if st[es.count_key] < es.patience:
            return False
        self.task.log(f"[{self.name}] early stop: {es.what} has not improved for {st[es.count_key]} epoch(s) "
                      f"(best {es.fmt.format(best)})")
        return True
