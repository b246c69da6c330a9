"""PyTorch eager reference of the trainer's TD3-TDCTM update (used by `trainer bench`).

The same computation as `learner/src/td3.rs`, written the straightforward eager way: nn.Linear
layers, two separate critics, torch.optim.Adam. Spread layer (trick 3) on, the paper's sizes: hidden 400,
batch 256, K nodes, policy delay 2. Two modes:

- `eager`: everything in float32, `torch.optim.Adam` (its default, the foreach implementation);
- `autocast-fused`: the forward passes under `torch.autocast("cpu", dtype=torch.bfloat16)` (bf16
  matrix products, float32 weights, losses and optimiser), and `torch.optim.Adam(fused=True)`: what a
  PyTorch user picks for bf16 training on a CPU.

Prints one JSON line: {"updates_per_s": ..., "mode": ...}. With `--check` it only checks that
torch imports. Where it does not (the default set-up, `scripts/setup.sh`, installs only the
libtorch that the trainer links, with which `import torch` fails), it says so on stderr and exits
with status 3.
"""

import argparse
import contextlib
import json
import sys
import time

try:
    import torch
    import torch.nn as nn
    import torch.nn.functional as F
except Exception as e:  # ImportError, or OSError/ValueError for a missing CUDA library
    first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    print(
        f"the PyTorch reference needs `import torch` in {sys.executable}, which fails ({first}). "
        "`scripts/setup.sh --python` adds the rest of PyTorch 2.15.0 to .venv (the default set-up has "
        "only the libtorch the trainer links); or give `trainer bench` --python PATH to a Python with "
        "torch, or --no-pytorch.",
        file=sys.stderr,
    )
    sys.exit(3)


class Spread(nn.Module):
    def __init__(self, k):
        super().__init__()
        self.k = k
        self.low = nn.Linear(3, 2 * k)

    def forward(self, s):
        bc, low = s[:, : 2 * self.k], s[:, 2 * self.k :]
        return torch.cat([bc, F.relu(self.low(low))], 1)


class Actor(nn.Module):
    def __init__(self, k, h):
        super().__init__()
        self.spread = Spread(k)
        self.l1, self.l2, self.out = nn.Linear(4 * k, h), nn.Linear(h, h), nn.Linear(h, 2)

    def forward(self, s):
        x = self.spread(s)
        return torch.tanh(self.out(F.relu(self.l2(F.relu(self.l1(x))))))


class Critic(nn.Module):
    def __init__(self, k, h):
        super().__init__()
        self.spread = Spread(k)
        self.l1, self.l2, self.out = nn.Linear(4 * k + 2, h), nn.Linear(h, h), nn.Linear(h, 1)

    def forward(self, s, a):
        x = torch.cat([self.spread(s), a], 1)
        return self.out(F.relu(self.l2(F.relu(self.l1(x)))))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--k", type=int, default=25)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--hidden", type=int, default=400)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--mode", choices=["eager", "autocast-fused"], default="eager")
    p.add_argument("--check", action="store_true", help="only check that torch imports")
    a = p.parse_args()
    if a.check:
        return
    fused = a.mode == "autocast-fused"

    def amp():
        if fused:
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    k, h, b = a.k, a.hidden, a.batch
    actor, q1, q2 = Actor(k, h), Critic(k, h), Critic(k, h)
    actor_t, q1_t, q2_t = Actor(k, h), Critic(k, h), Critic(k, h)
    for t, s in [(actor_t, actor), (q1_t, q1), (q2_t, q2)]:
        t.load_state_dict(s.state_dict())
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-4, fused=fused or None)
    opt_c = torch.optim.Adam(
        list(q1.parameters()) + list(q2.parameters()), lr=1e-4, fused=fused or None
    )
    n = 4096
    dim = 2 * k + 3
    obs, nxt = torch.rand(n, dim), torch.rand(n, dim)
    act, rew = torch.rand(n, 2) * 2 - 1, torch.rand(n, 1)
    # The trainer's target masks terminated only (trick 4); truncation needs no tensor here.
    term = torch.zeros(n, 1)
    gamma, tau = 0.99, 0.005
    it = 0

    def update():
        nonlocal it
        idx = torch.randint(0, n, (b,))
        s, a_, r, s2, d = obs[idx], act[idx], rew[idx], nxt[idx], term[idx]
        with torch.no_grad(), amp():
            noise = (torch.randn(b, 2) * 0.2).clamp(-0.5, 0.5)
            a2 = (actor_t(s2) + noise).clamp(-1, 1)
            y = r + (1 - d) * gamma * torch.min(q1_t(s2, a2), q2_t(s2, a2)).float()
        with amp():
            q1v, q2v = q1(s, a_), q2(s, a_)
        loss = F.mse_loss(q1v.float(), y) + F.mse_loss(q2v.float(), y)
        opt_c.zero_grad()
        loss.backward()
        opt_c.step()
        it += 1
        if it % 2 == 0:
            with amp():
                qa = q1(s, actor(s))
            al = -qa.float().mean()
            opt_a.zero_grad()
            al.backward()
            opt_a.step()
            with torch.no_grad():
                for t, s_ in [(actor_t, actor), (q1_t, q1), (q2_t, q2)]:
                    for pt, ps in zip(t.parameters(), s_.parameters(), strict=True):
                        pt.lerp_(ps, tau)

    for _ in range(20):
        update()
    start = time.perf_counter()
    count = 0
    while time.perf_counter() - start < a.seconds:
        update()
        count += 1
    print(json.dumps({"updates_per_s": count / (time.perf_counter() - start), "mode": a.mode}))


if __name__ == "__main__":
    main()
