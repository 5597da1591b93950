import copy

import pytest
import torch
from torch import nn

from keytween.model import ModelConfig, MotionUNet
from keytween.prepack import _REORDERED, prepack_convolutions
from test_model import SMALL, conditions

pytestmark = pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch has no oneDNN")


def pair(**config):
    """A small real network and a prepacked copy of it (same weights)."""
    torch.manual_seed(0)
    plain = MotionUNet(ModelConfig(**SMALL, **config)).eval()
    packed = copy.deepcopy(plain)
    assert prepack_convolutions(packed) == sum(type(m) is nn.Conv1d for m in packed.modules()) > 0
    return plain, packed


@pytest.mark.parametrize("rows,frames", [(1, 16), (2, 16), (6, 32), (2, 64), (3, 8)])
def test_prepacked_convolutions_give_conv1ds_numbers_at_every_shape(rows, frames):
    plain, packed = pair()
    noisy, timesteps, given = torch.randn(rows, frames, 263), torch.randint(0, 1000, (rows,)), conditions(rows, frames)
    with torch.inference_mode():
        for _ in range(2):  # the second call reuses the weights reordered by the first
            torch.testing.assert_close(
                packed(noisy, timesteps, given), plain(noisy, timesteps, given), rtol=1e-4, atol=1e-5
            )
    assert packed.stem in _REORDERED and plain.stem not in _REORDERED  # the prepacked path ran


def test_a_prepacked_network_trains_saves_and_copies_as_before():
    plain, packed = pair()
    assert packed.state_dict().keys() == plain.state_dict().keys()
    noisy, timesteps, given = torch.randn(2, 16, 263), torch.tensor([3, 700]), conditions()
    packed.train()
    loss = packed(noisy, timesteps, given).square().mean()  # gradients: the module's own forward
    loss.backward()
    conv = packed.stem
    assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0
    with torch.no_grad():  # an optimizer step changes the weights in place
        for parameter in packed.parameters():
            if parameter.grad is not None:
                parameter -= 0.1 * parameter.grad
        plain.load_state_dict(packed.state_dict())
    packed.eval()
    with torch.inference_mode():  # inference sees the new weights (reordered again), as a copy does
        want = plain(noisy, timesteps, given)
        torch.testing.assert_close(packed(noisy, timesteps, given), want, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(copy.deepcopy(packed)(noisy, timesteps, given), want, rtol=1e-4, atol=1e-5)


def test_bfloat16_autocast_takes_the_modules_own_path():
    plain, packed = pair()
    x = torch.randn(2, packed.stem.in_channels, 16)
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        got, want = packed.stem(x), plain.stem(x)
    assert got.dtype == want.dtype == torch.bfloat16 and torch.equal(got, want)
