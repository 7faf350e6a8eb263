"""Matching rules and recalls with bop_toolkit semantics."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.eval import calc_localization_scores, match_group_multi_threshold, match_poses, valid_gt_mask


def test_valid_gt_by_visibility_ranking() -> None:
    obj = [5, 5, 5, 6, 7]
    visib = [0.2, 0.9, 0.2, 0.05, 1.0]
    # inst_count 2 for obj 5: the two most visible; tie at 0.2 keeps the GT seen first (stable).
    np.testing.assert_array_equal(valid_gt_mask(obj, visib, {5: 2, 6: 1}), [True, True, False, True, False])
    np.testing.assert_array_equal(valid_gt_mask(obj, visib, {5: 1}), [False, True, False, False, False])
    # visib_gt_min >= 0 switches to the threshold rule.
    np.testing.assert_array_equal(valid_gt_mask(obj, visib, {5: 1, 6: 1}, visib_gt_min=0.1),
                                  [True, True, True, False, False])
    # Without visibilities the ranking is only allowed when it does not matter.
    np.testing.assert_array_equal(valid_gt_mask([5, 6], None, {5: 1}), [True, False])
    with pytest.raises(ValueError, match="visibility"):
        valid_gt_mask(obj, None, {5: 2})
    with pytest.raises(ValueError):
        valid_gt_mask(obj, visib[:2], {5: 1})


def test_match_strictness_ties_and_invalid_gt() -> None:
    # Strict: an error equal to the threshold does not match.
    assert match_poses([1.0], [[0.2]], 0.2).tolist() == [-1]
    assert match_poses([1.0], [[0.19999]], 0.2).tolist() == [0]
    # Tie between two GTs: the first one seen wins.
    assert match_poses([1.0], [[0.1, 0.1]], 0.2).tolist() == [0]
    # Greedy by score: the higher-scored estimate takes its best GT first.
    errs = [[0.05, 0.10], [0.01, 0.15]]
    assert match_poses([0.9, 0.5], errs, 0.2).tolist() == [0, 1]
    assert match_poses([0.4, 0.5], errs, 0.2).tolist() == [1, 0]
    # Equal scores keep input order (stable sort).
    assert match_poses([0.5, 0.5], errs, 0.2).tolist() == [0, 1]
    # Invalid GT never matched, even with a smaller error.
    assert match_poses([1.0], [[0.01, 0.30]], 0.35, gt_valid=[False, True]).tolist() == [1]
    assert match_poses([1.0], [[0.01, 0.30]], 0.2, gt_valid=[False, True]).tolist() == [-1]
    # Multi-element error: every element must pass.
    assert match_poses([1.0], [[[1.0, 6.0]]], [5.0, 5.0]).tolist() == [-1]
    with pytest.raises(ValueError):
        match_poses([1.0, 2.0], [[0.1]], 0.2)


def test_multi_threshold_equals_single_threshold_matching() -> None:
    rng = np.random.default_rng(0)
    ths = np.arange(0.05, 0.51, 0.05)
    for _ in range(200):
        n_e, n_g = rng.integers(1, 4), rng.integers(1, 4)
        errors = np.round(rng.random((n_e, n_g)) * 0.6, 2)  # rounding creates ties
        scores = np.round(rng.random(n_e), 1)
        valid = rng.random(n_g) > 0.3
        multi = match_group_multi_threshold(scores, errors, ths, valid)
        for k, th in enumerate(ths):
            m = match_poses(scores, errors, th, valid)
            expected = np.zeros(n_g, bool)
            expected[m[m >= 0]] = True
            np.testing.assert_array_equal(multi[k], expected)


def test_localization_scores() -> None:
    # The synthetic case of docs/bop_rules.md §4.4: error 0.01 vs an invalid GT, 0.30 vs the valid one.
    scene, obj, valid = [2, 2], [5, 5], [False, True]
    for th, recall in ((0.2, 0.0), (0.35, 1.0)):
        m = match_poses([1.0], [[0.01, 0.30]], th, gt_valid=valid)
        matched = np.zeros(2, bool)
        matched[m[m >= 0]] = True
        sc = calc_localization_scores([2], [5, 6], scene, obj, valid, matched)
        assert sc.recall == recall and sc.targets_count == 1 and sc.gt_count == 2
        assert sc.obj_recalls == {5: recall, 6: 0.0} and sc.mean_obj_recall == recall / 2
    # Two valid targets, one found: recall 0.5 (micro average over targets).
    sc = calc_localization_scores([1, 2], [5], [1, 2, 2], [5, 5, 5], [True, True, False], [True, False, True])
    assert sc.recall == 0.5 and sc.tp_count == 1 and sc.scene_recalls == {1: 1.0, 2: 0.0}
    assert calc_localization_scores([1], [5], [], [], [], []).recall == 0.0
