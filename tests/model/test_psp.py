"""PSP decoder pieces (`docs/method.md` §6.3)."""

from __future__ import annotations

import pytest
import torch

from hipose_bop.model.psp import LogSoftmaxConv, PSPModule, PSPUpsample


def test_psp_module_known_answer_global_pool() -> None:
    # One pyramid level of size 1 with identity convs: output = relu(mean + x) per channel.
    psp = PSPModule(2, 2, sizes=(1,))
    with torch.no_grad():
        psp.stages[0][1].weight.copy_(torch.eye(2).reshape(2, 2, 1, 1))
        psp.bottleneck.weight.copy_(torch.cat([torch.eye(2), torch.eye(2)], dim=1).reshape(2, 4, 1, 1))
        psp.bottleneck.bias.zero_()
    x = torch.randn(1, 2, 4, 4)
    expected = torch.relu(x + x.mean(dim=(2, 3), keepdim=True))
    torch.testing.assert_close(psp(x), expected)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_psp_shapes_batch_and_dtype(dtype: torch.dtype) -> None:
    psp = PSPModule(8, 16).to(dtype).eval()
    up = PSPUpsample(16, 4).to(dtype).eval()
    x = torch.randn(3, 8, 6, 6, dtype=dtype)
    y = up(psp(x))
    assert y.shape == (3, 4, 12, 12) and y.dtype == dtype
    torch.testing.assert_close(y[1:2], up(psp(x[1:2])))


def test_upsample_uses_align_corners() -> None:
    up = PSPUpsample(1, 1)
    x = torch.tensor([[[[0.0, 1.0], [2.0, 3.0]]]])
    # align_corners=True keeps the corner values exactly
    torch.testing.assert_close(up.conv[0](x)[0, 0, [0, -1]][:, [0, -1]], x[0, 0])


def test_log_softmax_conv_normalises_channels() -> None:
    head = LogSoftmaxConv(4, 4)
    out = head(torch.randn(2, 4, 3, 3))
    torch.testing.assert_close(out.exp().sum(dim=1), torch.ones(2, 3, 3))
    assert [k for k in head.state_dict()] == ["0.weight", "0.bias"]


def test_psp_rejects_wrong_channels() -> None:
    with pytest.raises(RuntimeError):
        PSPModule(8, 16)(torch.randn(1, 4, 6, 6))
