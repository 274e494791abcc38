import pytest
import torch
import torch.nn.functional as F

import ccrl.agent.models as models
from ccrl.agent.models import ConvMapEncoder
from ccrl.agent.pooling import max_pool2_relu


def _aten(x):
    return F.relu(F.max_pool2d(x, 2))


def _tied(*shape, seed=0):
    # Few distinct values, many of them equal within a window: ATen's tie rule must hold.
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(-2, 3, shape, generator=generator).float()


def _both(x, grad_seed=1):
    """Outputs and input gradients of the fused and ATen routes on copies of ``x``."""
    ours, theirs = x.clone().requires_grad_(), x.clone().requires_grad_()
    out_ours, out_theirs = max_pool2_relu(ours), _aten(theirs)
    grad = torch.randn(out_theirs.shape, generator=torch.Generator().manual_seed(grad_seed))
    out_ours.backward(grad)
    out_theirs.backward(grad)
    return out_ours, out_theirs, ours.grad, theirs.grad


@pytest.mark.parametrize("shape", [(6, 16, 24, 24), (4, 32, 10, 10), (3, 5, 7, 9), (8, 3, 2, 2)])
@pytest.mark.parametrize("channels_last", [True, False])
def test_same_values_and_gradients_as_aten_with_ties(shape, channels_last):
    x = _tied(*shape)
    x[0, 0], x[-1, -1] = -1.0, 1.0  # windows the ReLU cuts and windows it passes
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    out_ours, out_theirs, grad_ours, grad_theirs = _both(x)
    assert torch.equal(out_ours, out_theirs)
    assert torch.equal(grad_ours, grad_theirs)
    assert (grad_ours != 0).any() and (out_ours == 0).any()  # both sides of the ReLU met


def test_a_constant_window_passes_its_gradient_to_its_first_cell_only():
    x = torch.full((1, 1, 2, 2), 3.0, requires_grad=True)
    max_pool2_relu(x).sum().backward()
    assert x.grad.flatten().tolist() == [1.0, 0.0, 0.0, 0.0]


def test_nan_propagates_with_its_gradient_as_in_aten():
    x = torch.randn(2, 3, 4, 4)
    x[0, 1, 0, 1] = float("nan")
    x[1, 2, 3, 3] = float("nan")
    out_ours, out_theirs, grad_ours, grad_theirs = _both(x)
    torch.testing.assert_close(out_ours, out_theirs, rtol=0, atol=0, equal_nan=True)
    assert torch.equal(grad_ours, grad_theirs)


def test_without_gradient_the_same_values():
    x = _tied(5, 8, 12, 12, seed=3)
    with torch.no_grad():
        assert torch.equal(max_pool2_relu(x), _aten(x))
    assert torch.equal(max_pool2_relu(x), _aten(x))  # an input that needs no gradient


def test_other_dtypes_take_atens_route():
    x = _tied(2, 4, 6, 6).to(torch.bfloat16)
    assert max_pool2_relu(x).dtype == torch.bfloat16
    assert torch.equal(max_pool2_relu(x), _aten(x))


def test_the_encoders_features_and_weight_gradients_equal_todays_network(monkeypatch):
    # The encoder's clean and rotated passes (DrAC's) with the fused pool against the
    # same encoder on ATen's pool and ReLU: equal to 1e-6, on maps with constant regions.
    torch.manual_seed(0)
    encoder = ConvMapEncoder()
    maps = torch.randint(0, 3, (32, 2, 24, 24), dtype=torch.uint8) * 127

    def features_and_grads():
        encoder.zero_grad()
        features = torch.cat([encoder(maps), encoder.forward_with_rotation(maps, 1)])
        (features * torch.linspace(-1, 1, features.shape[-1])).sum().backward()
        return features.detach(), [p.grad.clone() for p in encoder.parameters()]

    fused, fused_grads = features_and_grads()
    monkeypatch.setattr(models, "max_pool2_relu", _aten)
    plain, plain_grads = features_and_grads()
    torch.testing.assert_close(fused, plain, rtol=0, atol=1e-6)
    for ours, theirs in zip(fused_grads, plain_grads):
        torch.testing.assert_close(ours, theirs, rtol=0, atol=1e-6)
