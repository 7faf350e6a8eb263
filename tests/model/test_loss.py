"""HiPose loss on hand-made tensors: values, masking, gradients, shapes, dtypes."""

from __future__ import annotations

import math

import pytest
import torch

from hipose_bop.model.loss import hipose_loss, select_object_outputs, split_head_output


def _tensors() -> tuple[torch.Tensor, ...]:
    # B=1, N=2, 2 bits. Point 0 predicted in the mask (logit 2), point 1 out (logit -2).
    mask_logit = torch.tensor([[[2.0, -2.0]]], requires_grad=True)
    code_logit = torch.tensor([[[1.0, 3.0], [-1.0, 0.5]]], requires_grad=True)
    mask_gt = torch.tensor([[1.0, 1.0]])
    code_gt = torch.tensor([[[1.0, 0.0], [1.0, 1.0]]])
    return mask_logit, code_logit, mask_gt, code_gt


def test_bce_parity_values() -> None:
    mask_logit, code_logit, mask_gt, code_gt = _tensors()
    terms = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, kind="bce", alpha=3.0)
    s2 = 1 / (1 + math.exp(-2))
    assert float(terms.mask.detach()) == pytest.approx(((1 - s2) + s2) / 2)
    # Point 1 is outside the predicted mask: its logits become 0 -> ln 2 each; mean over all 4.
    bce = lambda z, y: math.log(1 + math.exp(-z)) if y else math.log(1 + math.exp(z))  # noqa: E731
    expected_code = (bce(1.0, 1) + bce(-1.0, 1) + 2 * math.log(2)) / 4
    assert float(terms.code.detach()) == pytest.approx(expected_code, rel=1e-6)
    assert float(terms.total.detach()) == pytest.approx(float(terms.mask.detach()) + 3 * expected_code, rel=1e-6)
    terms.total.backward()
    assert torch.all(code_logit.grad[0, :, 1] == 0)  # no gradient outside the predicted mask
    assert torch.all(code_logit.grad[0, :, 0] != 0)


def test_l1_paper_values_and_masks() -> None:
    mask_logit, code_logit, mask_gt, code_gt = _tensors()
    sig = torch.sigmoid(code_logit.detach())[0]
    terms = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, kind="l1")
    expected = ((1 - sig[0, 0]) + (1 - sig[1, 0])) / 2  # only point 0 (in the predicted mask)
    assert float(terms.code.detach()) == pytest.approx(float(expected), rel=1e-6)
    all_pts = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, kind="l1", code_mask="gt")
    assert float(all_pts.code.detach()) == pytest.approx(float((sig - code_gt[0]).abs().mean()), rel=1e-6)
    empty = hipose_loss(torch.full((1, 1, 2), -5.0), code_logit, mask_gt, code_gt, kind="l1")
    assert float(empty.code.detach()) == 0.0


def test_bad_shapes_and_kinds() -> None:
    mask_logit, code_logit, mask_gt, code_gt = _tensors()
    with pytest.raises(ValueError, match="mask_logit"):
        hipose_loss(mask_logit[0], code_logit, mask_gt, code_gt)
    with pytest.raises(ValueError, match="code_gt"):
        hipose_loss(mask_logit, code_logit, mask_gt, code_gt[:, :1])
    with pytest.raises(ValueError, match="kind"):
        hipose_loss(mask_logit, code_logit, mask_gt, code_gt, kind="mse")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="code_mask"):
        hipose_loss(mask_logit, code_logit, mask_gt, code_gt, code_mask="all")  # type: ignore[arg-type]


def test_batch_mean_and_half_precision() -> None:
    g = torch.Generator().manual_seed(0)
    m, c = torch.randn(4, 1, 50, generator=g), torch.randn(4, 16, 50, generator=g)
    mg, cg = (torch.rand(4, 1, 50, generator=g) > 0.5).float(), (torch.rand(4, 16, 50, generator=g) > 0.5).float()
    full = hipose_loss(m, c, mg, cg)
    per = [hipose_loss(m[i : i + 1], c[i : i + 1], mg[i : i + 1], cg[i : i + 1]).total for i in range(4)]
    assert float(full.total) == pytest.approx(float(torch.stack(per).mean()), rel=1e-5)
    half = hipose_loss(m.half(), c.half(), mg, cg)
    assert half.total.dtype == torch.float32
    assert float(half.total) == pytest.approx(float(full.total), rel=1e-2)


def test_head_split_and_object_selection() -> None:
    logits = torch.arange(2 * 34 * 3, dtype=torch.float32).view(2, 34, 3)
    picked = select_object_outputs(logits, torch.tensor([1, 0]), 17)
    assert torch.equal(picked[0], logits[0, 17:]) and torch.equal(picked[1], logits[1, :17])
    mask, code = split_head_output({"logits": picked})
    assert mask.shape == (2, 1, 3) and code.shape == (2, 16, 3)
    with pytest.raises(ValueError, match="shape"):
        split_head_output(torch.zeros(2, 5, 3))
    with pytest.raises(ValueError, match="multiple"):
        select_object_outputs(torch.zeros(1, 20, 3), torch.tensor([0]), 17)


def test_bit_weight_decay_weights_coarse_bits_first() -> None:
    B, n_bits, N = 2, 16, 50
    g = torch.Generator().manual_seed(3)
    mask_logit = torch.randn(B, 1, N, generator=g)
    code_logit = torch.randn(B, n_bits, N, generator=g)
    mask_gt = torch.ones(B, 1, N)
    code_gt = (torch.rand(B, n_bits, N, generator=g) > 0.5).float()
    uniform = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, code_mask="none")
    same = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, code_mask="none", bit_weight_decay=1.0)
    assert float(same.code) == float(uniform.code)  # 1.0 is the original's uniform BCE
    gamma = 0.6
    weighted = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, code_mask="none", bit_weight_decay=gamma)
    per_bit = torch.nn.functional.binary_cross_entropy_with_logits(code_logit, code_gt, reduction="none").mean((0, 2))
    w = gamma ** torch.arange(n_bits, dtype=torch.float32)
    w = w * n_bits / w.sum()
    assert float(weighted.code) == pytest.approx(float((w * per_bit).mean()), rel=1e-6)
    # A wrong coarse bit costs more than a wrong fine bit.
    l1 = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, kind="l1", code_mask="none", bit_weight_decay=gamma)
    err = (torch.sigmoid(code_logit) - code_gt).abs().mean((0, 2))
    assert float(l1.code) == pytest.approx(float((w * err).sum() / n_bits), rel=1e-6)
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="bit_weight_decay"):
            hipose_loss(mask_logit, code_logit, mask_gt, code_gt, bit_weight_decay=bad)


def test_bce_mask_kind_does_not_saturate() -> None:
    mask_logit = torch.full((1, 1, 4), -8.0, requires_grad=True)  # saturated "background" logits
    mask_gt = torch.ones(1, 1, 4)
    code_logit, code_gt = torch.zeros(1, 16, 4), torch.zeros(1, 16, 4)
    l1 = hipose_loss(mask_logit, code_logit, mask_gt, code_gt)
    (g_l1,) = torch.autograd.grad(l1.mask, mask_logit)
    bce = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, mask_kind="bce")
    (g_bce,) = torch.autograd.grad(bce.mask, mask_logit)
    assert float(bce.mask.detach()) == pytest.approx(float(torch.nn.functional.softplus(torch.tensor(8.0))), rel=1e-6)
    assert g_l1.abs().max() < 1e-3 < g_bce.abs().min()  # L1 on the sigmoid has ~no gradient left
    with pytest.raises(ValueError, match="mask_kind"):
        hipose_loss(mask_logit, code_logit, mask_gt, code_gt, mask_kind="dice")
