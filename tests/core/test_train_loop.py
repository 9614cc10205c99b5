"""core.train.loop on a small real stage (an MLP with dropout fitting a linear map, AdamW,
checkpoints through core.train.common): limits, resume, epoch records, early stop, lr, logs, DDP stop."""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from core.train.common import lr_at
from core.train.loop import EarlyStop, RunLog, TrainLoop, dist_info, resume_checkpoint, save_on_rank0


@pytest.fixture(autouse=True, scope="module")
def one_thread(one_torch_thread):
    yield


@dataclass
class ToyConfig:
    lr: float = 1e-2
    warmup_steps: int = 2
    lr_schedule: str = "cosine"
    lr_min: float = 1e-4
    schedule_steps: int = 9
    epochs: int = 5
    checkpoint_minutes: float = 1e6
    log_every: int = 0
    export_minutes: float = 0.0
    patience: int = 0


class ToyStage:
    """10 samples, batches of 4, 4 and 2 in a per-epoch seeded order; dropout draws from torch's
    global RNG, so a resume is only identical if the checkpoint restores it."""

    def __init__(self, out: Path, *, resume: bool = False, val_curve=None, rank: int = 0, world: int = 1, **cfg):
        self.out, self.rank, self.world, self.device = Path(out), rank, world, "cpu"
        self.tcfg = ToyConfig(**cfg)
        g = torch.Generator().manual_seed(1)
        self.x = torch.randn(10, 3, generator=g)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5]) + 0.1 * torch.randn(10, generator=g)
        torch.manual_seed(0)
        self.model = torch.nn.Sequential(torch.nn.Linear(3, 16), torch.nn.Dropout(0.3), torch.nn.Linear(16, 1))
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=self.tcfg.lr)
        self.state = {"epoch": 0, "batch": 0, "step": 0, "train_seconds": 0.0, "history": []}
        self.val_curve, self.lines, self.saves, self.exports = val_curve, [], 0, []
        self.loop = TrainLoop(self, name="toy", early_stop=EarlyStop(self.tcfg.patience, "mse", "best_mse", "val mse",
                                                                     count_key="bad_mse_epochs"))
        if resume:
            st = resume_checkpoint(self.out / "checkpoint", model=self.model, optimizer=self.opt)
            self.state.update(st)

    def epoch_batches(self, epoch):
        order = np.random.default_rng([7, epoch]).permutation(10).tolist()
        return [order[i: i + 4] for i in range(0, 10, 4)]

    def train_step(self, idx, epoch, batch):
        self.model.train()
        loss = ((self.model(self.x[idx]).squeeze(-1) - self.y[idx]) ** 2).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {"mse": float(loss.detach()), "lr": self.opt.param_groups[0]["lr"]}

    @torch.no_grad()
    def validate(self):
        if self.val_curve is not None:   # a scripted val curve for the early-stop tests
            return {"mse": self.val_curve[self.state["epoch"]]}
        self.model.eval()
        return {"mse": float(((self.model(self.x).squeeze(-1) - self.y) ** 2).mean())}

    def format_epoch(self, rec, lr):
        return f"epoch {rec['epoch']} step {rec['step']} lr={lr:.2e} | mse={rec['train']['mse']:.4f}"

    def save(self):
        self.saves += 1
        save_on_rank0(self.out / "checkpoint", rank=self.rank, world=self.world, model=self.model,
                      optimizer=self.opt, state=self.state)

    def export(self, final=True):
        self.exports.append(final)
        return {"epoch": self.state["epoch"], "step": self.state["step"]}

    def log(self, msg):
        self.lines.append(msg)


def _params(stage):
    return [p.detach().clone() for p in stage.model.parameters()]


def test_resume_mid_epoch_replays_the_uninterrupted_run(tmp_path):
    a = ToyStage(tmp_path / "a")
    a.loop.run(max_steps=8)
    b = ToyStage(tmp_path / "b")
    b.loop.run(max_steps=4)   # 3 batches an epoch: step 4 is epoch 1, batch 1 of 3
    saved = json.loads((tmp_path / "b" / "checkpoint" / "state.json").read_text())["state"]
    assert (saved["epoch"], saved["batch"], saved["step"]) == (1, 1, 4)
    assert b.lines[-1] == "[toy] stopped at epoch 1 batch 1 step 4 (step limit)"
    b2 = ToyStage(tmp_path / "b", resume=True)
    out = b2.loop.run(max_steps=8)
    full = a.loop.step_losses
    assert b.loop.step_losses == full[:4] and b2.loop.step_losses == full[4:]
    assert all(torch.equal(p, q) for p, q in zip(_params(a), _params(b2)))
    assert out == {"epoch": 2, "step": 8} and b2.state["batch"] == 2
    # the epoch interrupted at step 4 is averaged over all three of its steps
    ep2 = b2.state["history"][1]
    assert ep2["step"] == 6 and ep2["train"]["mse"] == pytest.approx(np.mean([s["mse"] for s in full[3:6]]), rel=1e-12)
    assert [r["epoch"] for r in b2.state["history"]] == [1, 2]
    # the lr of every step is the warm-up + cosine of core.train.common
    assert [s["lr"] for s in full] == [lr_at(a.tcfg, i, 9) for i in range(8)]


def test_schedule_length_is_fixed_at_the_first_start(tmp_path):
    s = ToyStage(tmp_path / "s", schedule_steps=0)
    s.loop.run(max_steps=4)
    assert s.state["schedule_steps"] == 4
    s2 = ToyStage(tmp_path / "s", resume=True, schedule_steps=0)
    s2.loop.run(max_steps=7)   # a longer limit on resume does not stretch the cosine already under way
    assert s2.state["schedule_steps"] == 4
    assert [x["lr"] for x in s2.loop.step_losses] == [s.tcfg.lr_min] * 3


def test_warm_restart_continues_a_finished_schedule_and_resumes_identically(tmp_path):
    s = ToyStage(tmp_path / "w", epochs=20, patience=3)
    s.loop.run(max_steps=9)                      # the first schedule ends at step 9
    with pytest.raises(ValueError, match="beyond the checkpoint's step 9"):
        ToyStage(tmp_path / "w", resume=True, epochs=20).loop.run(max_steps=9, restart_lr=5e-3)
    whole = ToyStage(tmp_path / "w", resume=True, epochs=20, patience=3)
    whole.loop.run(max_steps=19, restart_lr=5e-3)
    assert whole.state["restart"] == {"start": 9, "end": 19, "lr": 5e-3}
    assert [x["lr"] for x in whole.loop.step_losses] == [lr_at(whole.tcfg, i, 10, peak=5e-3) for i in range(10)]
    assert any("warm restart at step 9" in line for line in whole.lines)
    # interrupted inside the restart (a time limit) and resumed with the same arguments: the same steps
    s2 = ToyStage(tmp_path / "w2", epochs=20, patience=3)
    s2.loop.run(max_steps=9)
    a = ToyStage(tmp_path / "w2", resume=True, epochs=20, patience=3)
    a.loop.run(max_steps=19, restart_lr=5e-3, max_minutes=0)
    assert a.state["step"] == 10
    b = ToyStage(tmp_path / "w2", resume=True, epochs=20, patience=3)
    b.loop.run(max_steps=19, restart_lr=5e-3)
    assert b.state["restart"] == {"start": 9, "end": 19, "lr": 5e-3}
    assert a.loop.step_losses + b.loop.step_losses == whole.loop.step_losses
    # the recipe run again: a finished stage trains no extra step, with or without its restart
    for kw in (dict(max_steps=19, restart_lr=5e-3), dict(max_steps=9)):
        again = ToyStage(tmp_path / "w2", resume=True, epochs=20, patience=3)
        again.loop.run(**kw)
        assert again.loop.step_losses == [] and again.state["step"] == 19
        assert "already at step 19" in again.lines[-1]
    assert all(torch.equal(p, q) for p, q in zip(_params(whole), _params(b)))


def test_stop_at_an_epoch_end_closes_the_epoch(tmp_path):
    s = ToyStage(tmp_path / "e")
    s.loop.run(max_steps=3)
    assert (s.state["epoch"], s.state["batch"], s.state["step"]) == (1, 0, 3)
    assert len(s.state["history"]) == 1 and set(s.state["history"][0]["val"]) == {"mse"}
    assert s.lines == [s.format_epoch(s.state["history"][0], s.loop.lr(3)),
                       "[toy] stopped at epoch 1 batch 0 step 3 (step limit)"]
    assert s.exports == [True]   # no interim export right before the final one
    assert s.saves == 2          # epoch end + stop


def test_epoch_budget_interim_exports_and_periodic_checkpoints(tmp_path):
    s = ToyStage(tmp_path / "x", checkpoint_minutes=0.0)   # a checkpoint after every step
    assert s.loop.run(epochs=2) == {"epoch": 2, "step": 6}
    assert s.exports == [False, False, True]
    assert s.saves == 6 + 2
    assert not any("stopped at" in m for m in s.lines)
    assert [m.split(" lr=")[0] for m in s.lines] == ["epoch 1 step 3", "epoch 2 step 6"]
    r = ToyStage(tmp_path / "y", export_minutes=1e6)
    r.loop.run(epochs=2)
    assert r.exports == [True] and r.saves == 2
    assert [rec["train"]["mse"] for rec in r.state["history"]] == [rec["train"]["mse"] for rec in s.state["history"]]


def test_time_limit_stops_after_the_step_that_crossed_it(tmp_path):
    s = ToyStage(tmp_path / "t")
    s.loop.run(max_minutes=0.0)
    assert s.state["step"] == 1 and s.state["train_seconds"] > 0
    assert s.lines[-1] == "[toy] stopped at epoch 0 batch 1 step 1 (time limit)"
    assert json.loads((tmp_path / "t" / "checkpoint" / "state.json").read_text())["state"]["step"] == 1


def test_early_stop_counts_across_a_resume(tmp_path):
    curve = [3.0, 2.0, 2.5, 2.1, 2.2, 1.0, 1.0]
    s = ToyStage(tmp_path / "p", patience=2, val_curve=curve)
    s.loop.run(max_steps=9)   # epochs 1-3: best 2.0 at epoch 2, one bad epoch
    assert s.state["best_mse"] == 2.0 and s.state["bad_mse_epochs"] == 1
    s2 = ToyStage(tmp_path / "p", resume=True, patience=2, val_curve=curve, epochs=10)
    s2.loop.run()
    assert s2.lines[-2:] == ["[toy] early stop: val mse has not improved for 2 epoch(s) (best 2.0000)",
                             "[toy] stopped at epoch 4 batch 0 step 12 (early stop)"]
    assert s2.state["epoch"] == 4 and s2.exports == [True]
    off = ToyStage(tmp_path / "q", patience=0, val_curve=curve, epochs=5)
    off.loop.run()
    assert off.state["epoch"] == 5 and "best_mse" not in off.state


def test_early_stop_waits_for_a_warm_restarts_midpoint(tmp_path):
    """The val loss rises while a restart's lr climbs: no early stop in its first half."""
    curve = [3.0, 2.0, 1.5] + [9.0] * 7 + [1.0, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8]
    s = ToyStage(tmp_path / "r", epochs=30, patience=2, val_curve=curve)
    s.loop.run(max_steps=9)                      # 3 epochs of 3 steps
    r = ToyStage(tmp_path / "r", resume=True, epochs=30, patience=2, val_curve=curve)
    r.loop.run(max_steps=54, restart_lr=5e-3)    # midpoint at step 31.5: epochs 4-10 (val 9.0) don't count
    assert "best_mse" in r.state and r.state["best_mse"] == 1.0
    assert r.lines[-2:] == ["[toy] early stop: val mse has not improved for 2 epoch(s) (best 1.0000)",
                            "[toy] stopped at epoch 13 batch 0 step 39 (early stop)"]


def test_progress_lines_average_the_last_steps(tmp_path):
    s = ToyStage(tmp_path / "l", log_every=2)
    s.loop.run(epochs=1)
    progress = [m for m in s.lines if m.startswith("  step")]
    assert len(progress) == 1
    m = re.fullmatch(r"  step 2 epoch 0 batch 2/3 \d+s lr=(\S+) \| mse=(\S+) lr=(\S+)", progress[0])
    assert m, progress[0]
    assert float(m.group(1)) == pytest.approx(lr_at(s.tcfg, 2, 9), rel=1e-2)
    assert float(m.group(2)) == pytest.approx((s.loop.step_losses[0]["mse"] + s.loop.step_losses[1]["mse"]) / 2, abs=1e-4)


def test_run_log_writes_on_rank_0_only(tmp_path):
    seen = []
    RunLog(tmp_path / "a" / "train.log", rank=0, echo=seen.append)("epoch 1")
    RunLog(tmp_path / "b" / "train.log", rank=1, echo=seen.append)("epoch 1")
    assert seen == ["epoch 1"] and (tmp_path / "a" / "train.log").read_text() == "epoch 1\n"
    assert not (tmp_path / "b").exists()


def test_resume_without_a_checkpoint_says_what_to_do(tmp_path):
    with pytest.raises(FileNotFoundError, match="run without --resume"):
        ToyStage(tmp_path / "none", resume=True)


def _ddp_worker(rank: int, world: int, init_file: str, out: str) -> None:
    import os

    import torch.distributed as dist

    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        assert dist_info() == (rank, world, rank)
        s = ToyStage(Path(out) / "run", rank=rank, world=world, epochs=10)
        s.loop.run(max_steps=2 if rank == 0 else None)   # only rank 0 has a limit
        (Path(out) / f"rank{rank}.json").write_text(json.dumps({"step": s.state["step"], "lines": s.lines}))
    finally:
        dist.destroy_process_group()


@pytest.mark.slow  # two processes import torch: ~10-30 s on the shared machine
def test_ranks_stop_at_the_same_step(tmp_path):
    import torch.multiprocessing as mp

    mp.spawn(_ddp_worker, args=(2, str(tmp_path / "init"), str(tmp_path)), nprocs=2, join=True)
    got = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in range(2)]
    assert [g["step"] for g in got] == [2, 2]
    assert got[1]["lines"][-1] == "[toy] stopped at epoch 0 batch 2 step 2 (another rank's limit)"
    assert got[0]["lines"][-1] == "[toy] stopped at epoch 0 batch 2 step 2 (step limit)"
