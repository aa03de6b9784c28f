"""Armada's networks in PyTorch, loaded from Armada checkpoints.

Pure Python (PyTorch and safetensors; the native module is not needed):

- :class:`PushGraspNet` — the push-grasp Q-networks (DenseNet trunks for colour and
  depth, a coarse or fine head per primitive) read on the network's own input, the
  rotated canvas. ``PushGraspNet.load(CHECKPOINT)`` infers the shape (blocks, growth,
  widths, shared or separate trunks, coarse or fine head) from the tensors, so it loads
  the ``compact`` and ``tiny`` presets and any ``--set net.push-grasp.*`` variant (a coarse
  push head beside a fine grasp head included) whose
  BatchNorm statistics are per image (``batchnorm = "always-train"``, the default).
- :class:`SacActor` — the pick-place SAC policy with the ``compact`` image extractor:
  ``SacActor.load(CHECKPOINT).mean_action(images, states)`` is the deterministic action
  that ``armada eval --task pick-place`` takes.

``CHECKPOINT`` is a run's ``checkpoints`` folder (its ``latest`` is read), one checkpoint
folder, or a ``model.safetensors`` file. Outputs equal Armada's within float32 rounding
(the parity test, ``tests/tests/torch_parity.rs``, allows 1e-4 relative to the outputs'
scale).
"""

from __future__ import annotations

import json
import os
import re
from typing import Dict, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["PushGraspNet", "SacActor", "load_tensors"]

#: BatchNorm's ε (PyTorch's and Armada's default).
_EPS = 1e-5


def load_tensors(checkpoint: str) -> Tuple[Dict[str, Tensor], dict]:
    """The model tensors and ``meta.json`` of a checkpoint (folder, root or file)."""
    from safetensors.torch import load_file

    path = checkpoint
    if os.path.isdir(path):
        latest = os.path.join(path, "latest")
        if os.path.isfile(latest):
            with open(latest, encoding="utf-8") as f:
                path = os.path.join(path, f.read().strip())
        path = os.path.join(path, "model.safetensors")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{checkpoint}: no model.safetensors (a checkpoint folder, "
                                "a run's checkpoints folder or the file itself)")
    meta_path = os.path.join(os.path.dirname(path), "meta.json")
    meta = {}
    if os.path.isfile(meta_path):
        with open(meta_path, encoding="utf-8") as f:
            meta = json.load(f)
    return load_file(path), meta


def _load_strict(module: nn.Module, named: Dict[str, Tensor], origin: str) -> None:
    """Loads every parameter and buffer of ``module`` (BatchNorm's step counter aside)."""
    result = module.load_state_dict(named, strict=False)
    missing = [k for k in result.missing_keys if not k.endswith("num_batches_tracked")]
    if missing or result.unexpected_keys:
        raise KeyError(f"{origin}: missing {missing}, unexpected {result.unexpected_keys}")


def _image_norm(x: Tensor, norm: nn.BatchNorm2d, relu: bool) -> Tensor:
    """BatchNorm with each image's own statistics (what BatchNorm in train mode computes
    for a batch of one: Armada's ``always-train``), optionally followed by a ReLU."""
    y = F.instance_norm(x, weight=norm.weight, bias=norm.bias, eps=_EPS)
    return F.relu(y) if relu else y


def _conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False)


class _DenseLayer(nn.Module):
    def __init__(self, cin: int, growth: int, bn_size: int):
        super().__init__()
        self.norm1 = nn.BatchNorm2d(cin)
        self.conv1 = _conv(cin, bn_size * growth, 1)
        self.norm2 = nn.BatchNorm2d(bn_size * growth)
        self.conv2 = _conv(bn_size * growth, growth, 3)

    def forward(self, x: Tensor) -> Tensor:
        y = self.conv1(_image_norm(x, self.norm1, True))
        y = self.conv2(_image_norm(y, self.norm2, True))
        return torch.cat([x, y], 1)


class _Transition(nn.Module):
    def __init__(self, cin: int):
        super().__init__()
        self.norm = nn.BatchNorm2d(cin)
        self.conv = _conv(cin, cin // 2, 1)


class DenseNetTrunk(nn.Module):
    """torchvision's ``densenet121().features`` layout, any size: returns the levels
    the heads read — the stem after BatchNorm and ReLU (stride 2), each dense block's
    output before its transition, and the final BatchNorm's output."""

    def __init__(self, blocks, growth: int, bn_size: int, init_features: int, stem_kernel: int):
        super().__init__()
        self.conv0 = nn.Conv2d(3, init_features, stem_kernel, stride=2,
                               padding=stem_kernel // 2, bias=False)
        self.norm0 = nn.BatchNorm2d(init_features)
        c = init_features
        self.blocks = nn.ModuleList()
        self.transitions = nn.ModuleList()
        for b, n in enumerate(blocks):
            layers = nn.ModuleList()
            for _ in range(n):
                layers.append(_DenseLayer(c, growth, bn_size))
                c += growth
            self.blocks.append(layers)
            if b + 1 < len(blocks):
                self.transitions.append(_Transition(c))
                c //= 2
        self.norm5 = nn.BatchNorm2d(c)

    def forward(self, x: Tensor):
        if x.shape[1] == 1:
            # A depth plane stands for three identical channels (the reference's input).
            x = x.expand(-1, 3, -1, -1)
        stem = _image_norm(self.conv0(x), self.norm0, True)
        x = F.max_pool2d(stem, 3, stride=2, padding=1)
        levels = [stem]
        for b, layers in enumerate(self.blocks):
            for layer in layers:
                x = layer(x)
            if b < len(self.transitions):
                t = self.transitions[b]
                levels.append(x)
                x = F.avg_pool2d(t.conv(_image_norm(x, t.norm, True)), 2)
        levels.append(_image_norm(x, self.norm5, False))
        return levels

    def load_named(self, tensors: Dict[str, Tensor], prefix: str) -> None:
        """Loads Armada's names (``denseblock1.denselayer1.conv1.weight``, ...)."""
        own = {}
        for name, _ in self.state_dict().items():
            m = re.match(r"blocks\.(\d+)\.(\d+)\.(.*)", name)
            if m:
                src = f"denseblock{int(m[1]) + 1}.denselayer{int(m[2]) + 1}.{m[3]}"
            else:
                m = re.match(r"transitions\.(\d+)\.(.*)", name)
                src = f"transition{int(m[1]) + 1}.{m[2]}" if m else name
            if src.endswith("num_batches_tracked"):
                continue
            if prefix + src not in tensors:
                raise KeyError(f"no tensor {prefix + src} in the checkpoint")
            own[name] = tensors[prefix + src]
        _load_strict(self, own, prefix)


class _CoarseHead(nn.Module):
    """The VPG head on the final level: BN → ReLU → 1×1 conv → BN → ReLU → 1×1 conv."""

    def __init__(self, c: int, hidden: int):
        super().__init__()
        self.norm0 = nn.BatchNorm2d(c)
        self.conv0 = _conv(c, hidden, 1)
        self.norm1 = nn.BatchNorm2d(hidden)
        self.conv1 = _conv(hidden, 1, 1)

    def forward(self, levels):
        x = self.conv0(_image_norm(levels[-1], self.norm0, True))
        return self.conv1(_image_norm(x, self.norm1, True))


class _FineHead(nn.Module):
    """Armada's fine head: a top-down decoder from the final level through the first
    block's output to the stem's, nearest 2× upsampling and a 1×1 projection added at
    each level, then BN → ReLU → 1×1 → BN → ReLU → 1×1 to one Q value per stride-2 cell."""

    def __init__(self, levels, trunk_stride: int, hidden: int):
        super().__init__()
        low, mid, top = levels[0], levels[1], levels[-1]
        self.top_norm = nn.BatchNorm2d(top)
        self.top = _conv(top, hidden, 1)
        self.mid_norm = nn.BatchNorm2d(mid)
        self.mid = _conv(mid, hidden, 1)
        self.low = _conv(low, hidden, 1)
        self.out_norm0 = nn.BatchNorm2d(hidden)
        self.out_conv0 = _conv(hidden, hidden, 1)
        self.out_norm1 = nn.BatchNorm2d(hidden)
        self.out_conv1 = _conv(hidden, 1, 1)
        self.top_up = trunk_stride // 4

    def forward(self, levels):
        t = self.top(_image_norm(levels[-1], self.top_norm, True))
        if self.top_up > 1:
            t = F.interpolate(t, scale_factor=self.top_up, mode="nearest")
        t = t + self.mid(_image_norm(levels[1], self.mid_norm, True))
        t = F.interpolate(t, scale_factor=2, mode="nearest") + self.low(levels[0])
        t = self.out_conv0(_image_norm(t, self.out_norm0, True))
        return self.out_conv1(_image_norm(t, self.out_norm1, True))


class PushGraspNet(nn.Module):
    """The push and grasp Q-networks on rotated canvases.

    ``forward(colour, depth)`` takes the canvases Armada's network reads — colour
    N×3×S×S normalised with ImageNet's mean and std, depth N×1×S×S as (d − 0.01) / 0.03,
    both turned to the rotation and padded (``PushGraspNet::canvas`` in ``armada-nets``)
    — and returns the push and grasp Q grids (N×1×G×G, canvas frame).
    """

    def __init__(self, trunk: dict, shared: bool, fine: bool, head_hidden: int,
                 fine_push: bool = None):
        super().__init__()
        self.shared = shared
        names = ["shared"] if shared else ["push", "grasp"]
        self.trunks = nn.ModuleDict({
            f"{n}_{kind}": DenseNetTrunk(**trunk) for n in names for kind in ("colour", "depth")
        })
        widths = self._level_widths(trunk)
        stride = 4 << (len(trunk["blocks"]) - 1)
        def make(is_fine):
            if is_fine:
                return _FineHead([2 * w for w in widths], stride, head_hidden)
            return _CoarseHead(2 * widths[-1], head_hidden)

        # The push head may be coarse beside a fine grasp head (fine_push_head = "no").
        self.push_head = make(fine if fine_push is None else fine_push)
        self.grasp_head = make(fine)

    @staticmethod
    def _level_widths(t: dict):
        c = t["init_features"]
        out = [c]
        for i, n in enumerate(t["blocks"]):
            c += n * t["growth"]
            if i + 1 < len(t["blocks"]):
                out.append(c)
                c //= 2
        out.append(c)
        return out

    def _features(self, name: str, colour: Tensor, depth: Tensor):
        fc = self.trunks[f"{name}_colour"](colour)
        fd = self.trunks[f"{name}_depth"](depth)
        return [torch.cat([c, d], 1) for c, d in zip(fc, fd)]

    def forward(self, colour: Tensor, depth: Tensor) -> Tuple[Tensor, Tensor]:
        if self.shared:
            f = self._features("shared", colour, depth)
            return self.push_head(f), self.grasp_head(f)
        return (self.push_head(self._features("push", colour, depth)),
                self.grasp_head(self._features("grasp", colour, depth)))

    @classmethod
    def load(cls, checkpoint: str) -> "PushGraspNet":
        """Builds the network a push-grasp checkpoint holds and loads its weights."""
        tensors, meta = load_tensors(checkpoint)
        if meta.get("task", "push-grasp") != "push-grasp":
            raise ValueError(f"{checkpoint}: a {meta['task']} checkpoint, not push-grasp")
        shared = "shared.colour.conv0.weight" in tensors
        first = "shared.colour." if shared else "push.colour."
        if first + "conv0.weight" not in tensors:
            raise KeyError(f"{checkpoint}: no push-grasp trunk ({first}conv0.weight)")
        blocks = []
        b = 1
        while f"{first}denseblock{b}.denselayer1.conv1.weight" in tensors:
            n = 0
            while f"{first}denseblock{b}.denselayer{n + 1}.conv1.weight" in tensors:
                n += 1
            blocks.append(n)
            b += 1
        conv0 = tensors[first + "conv0.weight"]
        conv1 = tensors[first + "denseblock1.denselayer1.conv1.weight"]
        growth = tensors[first + "denseblock1.denselayer1.conv2.weight"].shape[0]
        trunk = dict(blocks=blocks, growth=growth, bn_size=conv1.shape[0] // growth,
                     init_features=conv0.shape[0], stem_kernel=conv0.shape[2])
        fine = "grasp.head.top.weight" in tensors
        fine_push = "push.head.top.weight" in tensors
        hidden = tensors["grasp.head.top.weight" if fine else "grasp.head.conv0.weight"].shape[0]
        net = cls(trunk, shared, fine, hidden, fine_push=fine_push)
        for name in (["shared"] if shared else ["push", "grasp"]):
            for kind in ("colour", "depth"):
                net.trunks[f"{name}_{kind}"].load_named(tensors, f"{name}.{kind}.")
        for name, head in (("push", net.push_head), ("grasp", net.grasp_head)):
            prefix = f"{name}.head."
            own = {k: tensors[prefix + k] for k in head.state_dict()
                   if not k.endswith("num_batches_tracked")}
            _load_strict(head, own, prefix)
        return net.eval()


class SacActor(nn.Module):
    """The pick-place SAC policy (compact extractor): a 64×64 RGB image and the 26-d
    state to the pre-squash Gaussian's mean and log σ; ``mean_action`` is tanh(μ)."""

    def __init__(self, image_features: int = 64, state_features: int = 64,
                 hidden=(256, 256), state_dim: int = 26, action_dim: int = 7):
        super().__init__()
        # Non-overlapping patch convolutions as linear maps over (ky, kx, c) patches.
        self.patch0 = nn.Linear(4 * 4 * 3, 16)
        self.patch1 = nn.Linear(2 * 2 * 16, 32)
        self.image = nn.Linear(4 * 4 * 32, image_features)
        self.state = nn.Linear(state_dim, state_features)
        dims = [image_features + state_features, *hidden]
        self.body = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims, dims[1:]))
        self.mu = nn.Linear(dims[-1], action_dim)
        self.log_std = nn.Linear(dims[-1], action_dim)

    @staticmethod
    def _patches(x: Tensor, k: int) -> Tensor:
        """(B, H, W, C) → (B, H/k, W/k, k·k·C) in (ky, kx, c) order."""
        b, h, w, c = x.shape
        x = x.reshape(b, h // k, k, w // k, k, c).permute(0, 1, 3, 2, 4, 5)
        return x.reshape(b, h // k, w // k, k * k * c)

    def gaussian(self, images: Tensor, states: Tensor) -> Tuple[Tensor, Tensor]:
        """``images``: (B, 64, 64, 3) uint8 (as the environment gives them) or floats in
        [0, 255]; ``states``: (B, 26)."""
        x = images.float()
        b, h, w, c = x.shape
        # 2×2 mean pooling to 32×32, scaled to [0, 1].
        x = x.reshape(b, h // 2, 2, w // 2, 2, c).mean(dim=(2, 4)) / 255.0
        x = F.relu(self.patch0(self._patches(x, 4)))
        x = F.relu(self.patch1(self._patches(x, 2)))
        f = torch.cat([F.relu(self.image(x.flatten(1))), F.relu(self.state(states.float()))], 1)
        for layer in self.body:
            f = F.relu(layer(f))
        return self.mu(f), self.log_std(f).clamp(-20.0, 2.0)

    def mean_action(self, images: Tensor, states: Tensor) -> Tensor:
        return torch.tanh(self.gaussian(images, states)[0])

    def forward(self, images: Tensor, states: Tensor) -> Tensor:
        return self.mean_action(images, states)

    @classmethod
    def load(cls, checkpoint: str) -> "SacActor":
        """Builds the actor a pick-place checkpoint holds and loads its weights."""
        tensors, meta = load_tensors(checkpoint)
        if meta.get("task", "pick-place") != "pick-place":
            raise ValueError(f"{checkpoint}: a {meta['task']} checkpoint, not pick-place")
        prefix = "actor/actor."
        if prefix + "extractor.patch.0.weight" not in tensors:
            raise KeyError(f"{checkpoint}: no compact SAC actor ({prefix}extractor.patch.0."
                           "weight; the NatureCNN extractor is not built here)")
        t = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
        hidden = []
        while f"body.{len(hidden)}.weight" in t:
            hidden.append(t[f"body.{len(hidden)}.weight"].shape[0])
        net = cls(image_features=t["extractor.image.weight"].shape[0],
                  state_features=t["extractor.state.weight"].shape[0], hidden=hidden,
                  state_dim=t["extractor.state.weight"].shape[1],
                  action_dim=t["mu.weight"].shape[0])
        own = {
            # Armada stores patch kernels as (k·k·C_in, C_out); nn.Linear wants (out, in).
            "patch0.weight": t["extractor.patch.0.weight"].T,
            "patch0.bias": t["extractor.patch.0.bias"],
            "patch1.weight": t["extractor.patch.1.weight"].T,
            "patch1.bias": t["extractor.patch.1.bias"],
            "image.weight": t["extractor.image.weight"],
            "image.bias": t["extractor.image.bias"],
            "state.weight": t["extractor.state.weight"],
            "state.bias": t["extractor.state.bias"],
        }
        for i in range(len(hidden)):
            own[f"body.{i}.weight"] = t[f"body.{i}.weight"]
            own[f"body.{i}.bias"] = t[f"body.{i}.bias"]
        for name in ("mu", "log_std"):
            own[f"{name}.weight"] = t[f"{name}.weight"]
            own[f"{name}.bias"] = t[f"{name}.bias"]
        net.load_state_dict({k: v.contiguous() for k, v in own.items()})
        return net.eval()

