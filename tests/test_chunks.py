"""The map encoder's passes in chunks: the same function and gradients as one pass, and
the same numbers on any number of chunk threads."""

import pytest
import torch

from ccrl.agent.chunks import in_chunks
from ccrl.agent.models import ConvMapEncoder
from ccrl.threads import set_chunk_workers


@pytest.fixture(autouse=True)
def _one_worker_after():
    yield
    set_chunk_workers(1)


def _maps(batch=24, seed=0):
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 3, (batch, 2, 24, 24), dtype=torch.uint8, generator=generator) * 127


def _features_and_grads(encoder, maps, *, chunks, workers, rotation):
    set_chunk_workers(workers)
    encoder.grad_chunks = chunks
    encoder.zero_grad()
    features = encoder.forward_with_rotation(maps, 3) if rotation else encoder(maps)
    (features * torch.linspace(-1, 1, features.shape[-1])).sum().backward()
    return [features.detach()] + [p.grad.clone() for p in encoder.parameters()]


@pytest.mark.parametrize("rotation", [False, True])
@pytest.mark.parametrize("chunks", [2, 3, 5])
def test_chunks_compute_the_one_pass_features_and_gradients(rotation, chunks):
    torch.manual_seed(0)
    encoder, maps = ConvMapEncoder(), _maps()
    one_pass = _features_and_grads(encoder, maps, chunks=1, workers=1, rotation=rotation)
    chunked = _features_and_grads(encoder, maps, chunks=chunks, workers=2, rotation=rotation)
    for ours, theirs in zip(chunked, one_pass):
        torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-5)
    assert all(grad.abs().sum() > 0 for grad in chunked[1:])


@pytest.mark.parametrize("rotation", [False, True])
def test_the_same_numbers_bit_for_bit_on_one_two_or_three_threads(rotation):
    torch.manual_seed(0)
    encoder, maps = ConvMapEncoder(), _maps(batch=128)
    runs = [_features_and_grads(encoder, maps, chunks=chunks, workers=workers,
                                rotation=rotation)
            for chunks, workers in ((2, 1), (2, 2), (2, 1), (4, 1), (4, 3), (4, 2))]
    for first, *others in (runs[:3], runs[3:]):
        for run in others:
            assert all(torch.equal(ours, theirs) for ours, theirs in zip(run, first))


def test_one_pass_without_a_gradient_or_with_fewer_rows_than_chunks():
    calls = []

    def double(batch, weight):
        calls.append(batch.shape[0])
        return (batch * weight,)

    weight = torch.ones(3, requires_grad=True)
    with torch.no_grad():
        in_chunks(double, 4, torch.ones(8, 3), weight)
    in_chunks(double, 4, torch.ones(2, 3), weight)
    assert calls == [8, 1, 1]  # the no-grad pass whole; two rows: two chunks of one
    calls.clear()
    (out,) = in_chunks(double, 4, torch.arange(24.0).reshape(8, 3), weight)
    out.sum().backward()
    assert calls == [2, 2, 2, 2]
    assert torch.equal(weight.grad, torch.arange(24.0).reshape(8, 3).sum(0))


def test_a_parameter_the_function_leaves_unused_gets_no_gradient():
    used, unused = torch.ones(3, requires_grad=True), torch.ones(3, requires_grad=True)
    (out,) = in_chunks(lambda batch, a, b: (batch * a,), 2, torch.ones(4, 3), used, unused)
    out.sum().backward()
    assert torch.equal(used.grad, torch.full((3,), 4.0)) and unused.grad is None
