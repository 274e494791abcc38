"""A network's forward and backward passes over a batch in chunks, on the chunk workers.

``in_chunks(function, chunks, batch, *parameters)`` is ``function(batch, *parameters)`` for
a function of independent samples (each output row depends on its own batch row only),
computed as ``chunks`` slices of the batch, each forward and backward on its own autograd
graph, their parameter gradients summed in slice order. The sum is the same whatever
thread computed each slice, so a run's numbers do not depend on how many threads
:func:`ccrl.threads.run_chunks` has (``train.num_threads``, the machine's cores); they do
depend on ``chunks`` (a sum in another order rounds differently). On this project's
2-core CPU two half-minibatches of the map encoder, forward and backward, ran 1.7x (128
samples) to 2x (640) as fast on two threads as the whole minibatch on one, where a second
torch thread inside each operator gave 1.0x to 1.4x (docs/PERFORMANCE.md).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from ccrl.threads import run_chunks


class _InChunks(torch.autograd.Function):
    @staticmethod
    def forward(ctx, function, chunks, batch, *parameters):
        leaves = [parameter.detach().requires_grad_() for parameter in parameters]

        def forward_chunk(piece):
            with torch.enable_grad():
                return function(piece, *leaves)

        ctx.outputs = run_chunks(forward_chunk, batch.tensor_split(chunks))
        ctx.leaves = leaves
        return tuple(torch.cat([outputs[i].detach() for outputs in ctx.outputs])
                     for i in range(len(ctx.outputs[0])))

    @staticmethod
    def backward(ctx, *grads):
        sizes = [outputs[0].shape[0] for outputs in ctx.outputs]
        grad_pieces = [grad.split(sizes) for grad in grads]

        def backward_chunk(index):
            return torch.autograd.grad(ctx.outputs[index], ctx.leaves,
                                       [pieces[index] for pieces in grad_pieces],
                                       allow_unused=True)

        per_chunk = run_chunks(backward_chunk, range(len(sizes)))
        ctx.outputs = ctx.leaves = None  # the chunks' graphs are done with
        totals = []
        for i, leaf in enumerate(per_chunk[0]):
            parts = [chunk[i] for chunk in per_chunk if chunk[i] is not None]
            total = parts[0] if parts else None
            for part in parts[1:]:  # in chunk order: the same sum on any thread count
                total = total + part
            totals.append(total)
        return (None, None, None, *totals)


def in_chunks(function: Callable[..., tuple[torch.Tensor, ...]], chunks: int,
              batch: torch.Tensor, *parameters: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``function(batch, *parameters)`` (a tuple of ``[B, ...]`` tensors), in ``chunks``
    slices of the batch's first dimension where a gradient will be taken (the module's
    docstring); in one pass otherwise, on a GPU (whose kernels one pass fills better),
    under autocast (thread-local, so a chunk thread would not inherit it) or
    ``torch.compile``. Chunks are at least one row each. ``batch`` itself gets no
    gradient."""
    chunks = min(chunks, batch.shape[0])
    wanted = torch.is_grad_enabled() and any(p.requires_grad for p in parameters)
    if (chunks < 2 or not wanted or batch.device.type != "cpu"
            or torch.is_autocast_enabled(batch.device.type) or torch.compiler.is_compiling()):
        return function(batch, *parameters)
    return _InChunks.apply(function, chunks, batch.detach(), *parameters)
