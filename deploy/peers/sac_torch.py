"""PyTorch twin of `armada bench sac`: the same pick-place SAC networks, batches and
update order, timed the same way (mean of N updates after one warm-up), so the two can
run in the same minute and be compared as ratios.

Networks (common/src/nets/sac.rs): separate actor and critic extractors, each a CNN
over the 64x64 RGB image + a linear layer over the 26-d state (64 + 64 features; the
critic's extractor feeds both Q heads), MLP [256, 256] heads, tanh-squashed Gaussian
actor, twin critics with Polyak targets, learned temperature; Adam lr 3e-4.
  compact:    2x average pooling (done once when the batch is prepared, as Armada does),
              conv 3->16 4x4/4, conv 16->32 2x2/2, linear 512->64
  nature-cnn: conv 32 8x8/4, 64 4x4/2, 64 3x3/1, linear 1024->256 (SB3's NatureCNN)

Usage: python sac_torch.py [--reps 5] [--threads 2]
Prints JSON lines {"bench", "value", "unit"} with the names `armada bench sac` uses,
prefixed `torch_`.
"""
import argparse, json, math, time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Extractor(nn.Module):
    def __init__(self, kind):
        super().__init__()
        if kind == "compact":
            self.cnn = nn.Sequential(nn.Conv2d(3, 16, 4, 4), nn.ReLU(), nn.Conv2d(16, 32, 2, 2), nn.ReLU())
            flat, feat = 32 * 4 * 4, 64
        else:
            self.cnn = nn.Sequential(nn.Conv2d(3, 32, 8, 4), nn.ReLU(), nn.Conv2d(32, 64, 4, 2), nn.ReLU(),
                                     nn.Conv2d(64, 64, 3, 1), nn.ReLU())
            flat, feat = 64 * 4 * 4, 256
        self.image = nn.Linear(flat, feat)
        self.state = nn.Linear(26, 64)
        self.out_dim = feat + 64

    def forward(self, img, st):
        x = self.cnn(img).flatten(1)
        return torch.cat([F.relu(self.image(x)), F.relu(self.state(st))], 1)


def mlp(i, o):
    return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, o))


class Actor(nn.Module):
    def __init__(self, kind):
        super().__init__()
        self.ext = Extractor(kind)
        self.body = nn.Sequential(nn.Linear(self.ext.out_dim, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU())
        self.mu = nn.Linear(256, 7)
        self.log_std = nn.Linear(256, 7)

    def sample(self, img, st):
        h = self.body(self.ext(img, st))
        mu, log_std = self.mu(h), self.log_std(h).clamp(-20, 2)
        std = log_std.exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mu) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(1)
        logp = logp - torch.log(1 - a ** 2 + 1e-6).sum(1)
        return a, logp


class Critic(nn.Module):
    def __init__(self, kind):
        super().__init__()
        self.ext = Extractor(kind)
        self.q1 = mlp(self.ext.out_dim + 7, 1)
        self.q2 = mlp(self.ext.out_dim + 7, 1)

    def forward(self, img, st, a):
        x = torch.cat([self.ext(img, st), a], 1)
        return self.q1(x).squeeze(1), self.q2(x).squeeze(1)


class Sac:
    def __init__(self, kind):
        self.actor, self.critic, self.target = Actor(kind), Critic(kind), Critic(kind)
        self.target.load_state_dict(self.critic.state_dict())
        self.log_alpha = torch.tensor([math.log(0.1)], requires_grad=True)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), 3e-4)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), 3e-4)
        self.opt_t = torch.optim.Adam([self.log_alpha], 3e-4)

    def update(self, b):
        img, st, act, rew, nimg, nst, done = b
        # stable-baselines3's order: temperature, critic, actor, Polyak.
        a_pi, logp = self.actor.sample(img, st)
        alpha_loss = -(self.log_alpha * (logp + -7.0).detach()).mean()
        self.opt_t.zero_grad(); alpha_loss.backward(); self.opt_t.step()
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            na, nlogp = self.actor.sample(nimg, nst)
            t1, t2 = self.target(nimg, nst, na)
            y = 0.1 * rew + 0.99 * (1 - done) * (torch.min(t1, t2) - alpha * nlogp)
        q1, q2 = self.critic(img, st, act)
        closs = 0.5 * (F.mse_loss(q1, y) + F.mse_loss(q2, y))
        self.opt_c.zero_grad(); closs.backward(); self.opt_c.step()
        q1p, q2p = self.critic(img, st, a_pi)
        aloss = (alpha * logp - torch.min(q1p, q2p)).mean()
        self.opt_a.zero_grad(); aloss.backward(); self.opt_a.step()
        with torch.no_grad():
            for p, tp in zip(self.critic.parameters(), self.target.parameters()):
                tp.mul_(0.995).add_(0.005 * p)


def batch(kind, n):
    side = 32 if kind == "compact" else 64  # compact images arrive pooled, as in Armada
    img = lambda: torch.rand(n, 3, side, side)
    return (img(), torch.rand(n, 26) * 2 - 1, torch.rand(n, 7) * 2 - 1, torch.rand(n) * 2 - 1,
            img(), torch.rand(n, 26) * 2 - 1, torch.zeros(n))


def update_ms(kind, n, reps):
    sac, b = Sac(kind), batch(kind, n)
    sac.update(b)
    t0 = time.perf_counter()
    for _ in range(reps):
        sac.update(b)
    return (time.perf_counter() - t0) * 1e3 / reps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.manual_seed(7)
    torch.set_num_threads(a.threads)
    emit = lambda name, v: print(json.dumps({"bench": "torch_" + name, "value": v, "unit": "ms"}), flush=True)
    emit("sac_update_b256_ms", update_ms("compact", 256, a.reps))
    emit("sac_update_b64_ms", update_ms("compact", 64, a.reps))
    emit("sac_naturecnn_update_b256_ms", update_ms("nature-cnn", 256, max(1, (a.reps + 1) // 2)))
    # One sampled action for one observation, from the raw 64x64 uint8 image (Armada's
    # `act`: prepare the image, then sample).
    actor = Actor("compact")
    img8, st = torch.full((1, 3, 64, 64), 128, dtype=torch.uint8), torch.full((1, 26), 0.1)
    act = lambda: actor.sample(F.avg_pool2d(img8.float() / 255.0, 2), st)[0]
    with torch.no_grad():
        act()
        n = 200
        t0 = time.perf_counter()
        for _ in range(n):
            act()
        emit("sac_inference_ms", (time.perf_counter() - t0) * 1e3 / n)


if __name__ == "__main__":
    main()
