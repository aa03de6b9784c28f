"""Armada's checkpoints in PyTorch give Armada's outputs (run by tests/tests/torch_parity.rs,
which writes the checkpoints, inputs and Armada's outputs into ARMADA_PARITY_DIR)."""

import os

import pytest
import torch
from safetensors.torch import load_file

from armada.pytorch import PushGraspNet, SacActor

#: Largest difference allowed, relative to the largest |output|: float32 rounding
#: through a few dozen layers, in different summation orders.
RTOL = 1e-4


def fixture_dir():
    d = os.environ.get("ARMADA_PARITY_DIR")
    if not d:
        pytest.fail("ARMADA_PARITY_DIR is not set: run `cargo test --test torch_parity`, "
                    "which writes the checkpoints and Armada's outputs")
    return d


def close(ours, theirs, what):
    scale = theirs.abs().max().item()
    err = (ours - theirs).abs().max().item()
    assert ours.shape == theirs.shape, f"{what}: {tuple(ours.shape)} vs {tuple(theirs.shape)}"
    assert scale > 0, f"{what}: Armada's outputs are all zero"
    assert err <= RTOL * scale, f"{what}: max |Δ| {err:.3g} against max |out| {scale:.3g}"


@pytest.mark.parametrize("name", ["push-grasp", "push-grasp-coarse-push"])
def test_push_grasp_q_grids_match(name):
    d = fixture_dir()
    net = PushGraspNet.load(os.path.join(d, name))
    io = load_file(os.path.join(d, f"{name}-io.safetensors"))
    rotations = sorted({int(k.split(".")[1]) for k in io})
    assert rotations, "no rotations in the fixture"
    with torch.no_grad():
        for k in rotations:
            push, grasp = net(io[f"colour.{k}"], io[f"depth.{k}"])
            close(push, io[f"push.{k}"], f"push, rotation {k}")
            close(grasp, io[f"grasp.{k}"], f"grasp, rotation {k}")


def test_sac_actor_matches():
    d = fixture_dir()
    actor = SacActor.load(os.path.join(d, "pick-place"))
    io = load_file(os.path.join(d, "pick-place-io.safetensors"))
    with torch.no_grad():
        mu, log_std = actor.gaussian(io["image"], io["state"])
        close(mu, io["mu"], "μ")
        close(log_std, io["log_std"], "log σ")
        close(actor.mean_action(io["image"], io["state"]), io["action"], "tanh(μ)")


def test_a_checkpoint_of_the_other_task_is_refused():
    d = fixture_dir()
    with pytest.raises((ValueError, KeyError)):
        SacActor.load(os.path.join(d, "push-grasp"))
    with pytest.raises((ValueError, KeyError)):
        PushGraspNet.load(os.path.join(d, "pick-place"))
