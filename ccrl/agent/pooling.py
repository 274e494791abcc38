"""2x2 max-pool then ReLU in one pass each way, for the map encoder's float32 CPU batches.

``F.relu(F.max_pool2d(x, 2))`` on CPU costs about a quarter of a PPO update at the
paper's sizes, more than its arithmetic: the pool writes an int64 index per output, its
backward zero-fills the whole input-sized gradient before scattering into it, and the
ReLU reads and writes the pooled map again each way. :func:`max_pool2_relu` computes the
same function with the same gradient: forward keeps one byte per output (which of the
window's four cells won, or that the ReLU cut it), backward writes each input cell's
gradient once. A window's first maximum in row-major order wins ties, as ATen's pool
picks (the state maps have large constant regions, so ties are the rule), and NaN
propagates as there.

The kernels run on channels-last memory (``[N, H, W, C]`` contiguous, the layout the
encoder's convolutions use), innermost over channels. Anything else (another dtype or
device, a tensor that needs a second derivative, a graph being compiled) takes ATen's
route, so every caller may use this in place of the pair of calls.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
import torch.nn.functional as F

#: A window's code when the ReLU cut its maximum: no input cell gets gradient.
_CUT = 4


@numba.njit(cache=True, nogil=True)
def _forward(x, out, code):
    """``out``, ``code`` [N, H // 2, W // 2, C] from ``x`` [N, H, W, C]."""
    n_batch, height, width, channels = out.shape
    for n in range(n_batch):
        for i in range(height):
            for j in range(width):
                for c in range(channels):
                    best = x[n, 2 * i, 2 * j, c]
                    winner = 0
                    value = x[n, 2 * i, 2 * j + 1, c]
                    if value > best or np.isnan(value):
                        best, winner = value, 1
                    value = x[n, 2 * i + 1, 2 * j, c]
                    if value > best or np.isnan(value):
                        best, winner = value, 2
                    value = x[n, 2 * i + 1, 2 * j + 1, c]
                    if value > best or np.isnan(value):
                        best, winner = value, 3
                    # ReLU's backward stops gradient where x <= 0 (so a NaN passes it).
                    if best <= 0:
                        out[n, i, j, c] = 0
                        code[n, i, j, c] = _CUT
                    else:
                        out[n, i, j, c] = best
                        code[n, i, j, c] = winner


@numba.njit(cache=True, nogil=True)
def _backward(grad_out, code, grad_in):
    """``grad_in`` [N, H, W, C] from ``grad_out`` and ``code`` [N, H // 2, W // 2, C]; a
    row or column the pool left out (odd H or W) gets zero."""
    n_batch, height, width, channels = grad_out.shape
    for n in range(n_batch):
        for i in range(height):
            for di in range(2):
                for j in range(width):
                    for dj in range(2):
                        winner = 2 * di + dj
                        for c in range(channels):
                            if code[n, i, j, c] == winner:
                                grad_in[n, 2 * i + di, 2 * j + dj, c] = grad_out[n, i, j, c]
                            else:
                                grad_in[n, 2 * i + di, 2 * j + dj, c] = 0
        for r in range(2 * height, grad_in.shape[1]):
            grad_in[n, r] = 0
        for r in range(2 * height):
            for s in range(2 * width, grad_in.shape[2]):
                grad_in[n, r, s] = 0


def _channels_last(x: torch.Tensor) -> torch.Tensor:
    """``x`` [N, C, H, W] as its ``[N, H, W, C]`` contiguous view (copied if need be)."""
    return x.contiguous(memory_format=torch.channels_last).permute(0, 2, 3, 1)


def _pool(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The pooled map [N, C, H/2, W/2] (channels-last memory) and each window's code
    [N, H/2, W/2, C] (uint8) of ``x`` [N, C, H, W]."""
    batch, channels, height, width = x.shape
    out = x.new_empty(batch, height // 2, width // 2, channels)
    code = torch.empty(out.shape, dtype=torch.uint8)
    _forward(_channels_last(x.detach()).numpy(), out.numpy(), code.numpy())
    return out.permute(0, 3, 1, 2), code


class _MaxPool2ReLU(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        out, code = _pool(x)
        ctx.save_for_backward(code)
        ctx.input_size = x.shape[2:]
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (code,) = ctx.saved_tensors
        batch, height, width, channels = code.shape
        grad_in = grad.new_empty(batch, *ctx.input_size, channels)
        _backward(_channels_last(grad).numpy(), code.numpy(), grad_in.numpy())
        return grad_in.permute(0, 3, 1, 2)


def _fused(x: torch.Tensor) -> bool:
    return (x.device.type == "cpu" and x.dtype == torch.float32 and x.dim() == 4
            and not torch.compiler.is_compiling())


def max_pool2_relu(x: torch.Tensor) -> torch.Tensor:
    """``F.relu(F.max_pool2d(x, 2))`` of ``x`` [N, C, H, W], fused where it can be (the
    module's docstring); the result has channels-last memory either way on CPU."""
    if not _fused(x):
        return F.relu(F.max_pool2d(x, 2))
    if torch.is_grad_enabled() and x.requires_grad:
        return _MaxPool2ReLU.apply(x)
    return _pool(x)[0]

