"""Fit a run's actor offline to the teacher's labels in its checkpoint, for `trainer eval` to fly.

A probe of behaviour cloning outside the trainer (docs/TRAINER.md, "Noisy demonstrations"): it
reads a taught run's checkpoint (`[teacher] demos > 0`, so that it holds the demonstrations'
buffer with their labels, `demos.obs` and `demos.teacher`), starts from the checkpoint's actor
(the trainer's own initial weights when the run did no update), takes Adam steps of the cloning
loss on minibatches of the labelled rows in PyTorch, and writes a copy of the checkpoint with the
fitted actor (and its target) into OUT, beside the run's config and map, so that

    target/release/trainer eval --checkpoint OUT --set validation

flies the clone. The network is the paper's actor (dimension spread on, two hidden layers, as
`uavdc.load_policy` reads it), with the run's Fourier features where it has them (`[td3]
fourier`: the checkpoint's fixed `actor.fourier.w`, never stepped here either); the loss is the
trainer's cloning term, `--distance action` (the gap of the actor's outputs, each heading the
short way round) or `move` (the gap of the moves `(v/v_max)(cos θ, sin θ)`: `[td3]
bc_distance`). Every 1000 steps it prints the minibatch loss and the share of all labelled rows
whose heading is more than 45° off the label.

usage: scripts/clone_offline.py RUN_DIR OUT_DIR [--distance action|move] [--steps N]
       [--lr LR] [--batch B] [--seed S]
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open
from safetensors.numpy import save_file


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="a taught run's directory (checkpoint.safetensors)")
    p.add_argument("out", type=Path, help="the folder to write the fitted checkpoint into")
    p.add_argument("--distance", choices=["action", "move"], default="move")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    if a.steps < 1 or a.batch < 1 or not a.lr > 0:
        p.error("--steps, --batch and --lr must be positive")
    ck = a.run / "checkpoint.safetensors"
    if not ck.is_file():
        p.error(f"{ck}: no checkpoint (a run directory holds checkpoint.safetensors)")
    torch.manual_seed(a.seed)
    torch.set_num_threads(1)
    with safe_open(ck, "np") as f:
        meta = f.metadata()
        t = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open has keys(), no iterator)
    if "demos.teacher" not in t:
        p.error(f"{ck}: no labelled demonstrations (train with [teacher] demos > 0 and td3.bc_weight > 0)")
    if "actor.spread.w" not in t or t["actor.spread.w"].shape[0] != 3 or "actor.l3.w" in t:
        p.error(
            f"{ck}: this probe fits the paper's actor (ζ in the state, dimension spread, two hidden "
            'layers) from a checkpoint of the reference backend (td3.backend = "reference")'
        )
    has = t["demos.labelled"] > 0.5
    obs, lab = t["demos.obs"][has], t["demos.teacher"][has]
    if lab.shape[1] != 2:
        p.error(f"{ck}: actions of {lab.shape[1]} components; this probe fits one UAV at a fixed altitude")
    k = (obs.shape[1] - 3) // 2
    fourier = f", Fourier features {t['actor.fourier.w'].shape[1]}" if "actor.fourier.w" in t else ""
    print(f"{len(obs)} labelled rows, K = {k}{fourier}", flush=True)
    # The Fourier matrix (td3.fourier) is a fixed input, not a parameter.
    fw = torch.tensor(t["actor.fourier.w"]) if "actor.fourier.w" in t else None
    params = {
        n[len("actor.") :]: torch.tensor(v, requires_grad=True)
        for n, v in t.items()
        if n.startswith("actor.") and n != "actor.fourier.w"
    }
    opt = torch.optim.Adam(params.values(), lr=a.lr)

    def actor(o: torch.Tensor) -> torch.Tensor:
        x = torch.cat([o[:, : 2 * k], torch.relu(o[:, 2 * k :] @ params["spread.w"] + params["spread.b"])], 1)
        if fw is not None:
            z = o[:, 2 * k : 2 * k + fw.shape[0]] @ fw
            x = torch.cat([x, torch.sin(z), torch.cos(z)], 1)
        h = torch.relu(x @ params["l1.w"] + params["l1.b"])
        h = torch.relu(h @ params["l2.w"] + params["l2.b"])
        return torch.tanh(h @ params["out.w"] + params["out.b"])

    def action_gap(u: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        d = u - y
        return torch.stack([d[:, 0] - torch.round(d[:, 0] / 2) * 2, d[:, 1]], 1)

    def moves(u: torch.Tensor) -> torch.Tensor:
        theta, v = np.pi * (u[:, 0] + 1), (u[:, 1] + 1) / 2
        return torch.stack([v * torch.cos(theta), v * torch.sin(theta)], 1)

    def loss_of(u: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        gap = moves(u) - moves(y) if a.distance == "move" else action_gap(u, y)
        return (gap**2).sum(1).mean()

    o_all, y_all = torch.tensor(obs), torch.tensor(lab)
    g = torch.Generator().manual_seed(a.seed)
    for step in range(a.steps):
        i = torch.randint(0, len(o_all), (a.batch,), generator=g)
        loss = loss_of(actor(o_all[i]), y_all[i])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 1000 == 0 or step == a.steps - 1:
            with torch.no_grad():
                off = (action_gap(actor(o_all), y_all)[:, 0].abs() * 180 > 45).float().mean()
            print(f"step {step}: loss {loss.item():.4f}, heading > 45° off on {off.item():.1%} of the rows", flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    for n, v in params.items():
        t["actor." + n] = v.detach().numpy()
        t["actor_target." + n] = v.detach().numpy()
    # Written beside and renamed into place, so a stopped probe leaves no half-written file.
    part = a.out / "checkpoint.safetensors.part"
    save_file({n: np.ascontiguousarray(v) for n, v in t.items()}, part, metadata=meta)
    part.replace(a.out / "checkpoint.safetensors")
    for name in ("config.toml", "map.json"):
        if (a.run / name).exists():
            shutil.copy(a.run / name, a.out / name)
    print(f"wrote {a.out / 'checkpoint.safetensors'}: trainer eval --checkpoint {a.out} --set validation")
    return 0


if __name__ == "__main__":
    sys.exit(main())
