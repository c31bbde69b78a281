"""The rectangle metric against hand-computed geometry (exact polygons, tolerances stated per test)."""

import math

import numpy as np
import pytest

from grasp_sim.data.metric import (
    RectangleMetricSummary,
    angle_diff,
    clip_convex,
    evaluate,
    is_correct,
    polygon_area,
    rect_iou,
    top_k_correct,
)
from grasp_sim.networks.labels import rectangle_corners

DEG = math.pi / 180


@pytest.mark.parametrize(
    "rect", [(0, 0, 0, 10, 20), (50.5, 30.2, 0.7, 33, 7), (5, 5, -1.5, 2, 40), (100, 80, math.pi / 4, 12, 12)]
)
def test_identical_rectangles_have_iou_one(rect):
    assert rect_iou(rect, rect) == pytest.approx(1.0, abs=1e-12)
    assert is_correct(rect, [rect])


def test_axis_aligned_overlap_by_hand():
    # A spans u ∈ [−5, 5], v ∈ [−10, 10]; B is A shifted by (3, 4): overlap 7 × 16 = 112, union 400 − 112 = 288
    a, b = (0, 0, 0, 10, 20), (3, 4, 0, 10, 20)
    assert rect_iou(a, b) == pytest.approx(112 / 288, abs=1e-12)
    assert rect_iou(b, a) == pytest.approx(112 / 288, abs=1e-12)
    # θ = π/2 puts the width along v: (0, 0, π/2, 20, 10) covers the same pixels as A, yet is 90° off
    swapped = (0, 0, math.pi / 2, 20, 10)
    assert rect_iou(a, swapped) == pytest.approx(1.0, abs=1e-12)
    assert not is_correct(swapped, [a])
    # disjoint and touching rectangles
    assert rect_iou(a, (10, 0, 0, 10, 20)) == 0.0
    assert rect_iou(a, (30, 30, 0.3, 10, 20)) == 0.0


def test_square_rotated_45_degrees_gives_a_regular_octagon():
    # two squares of side a about one centre, 45° apart: a regular octagon of apothem a/2,
    # area 8 (a/2)² tan(π/8) = 2 (√2 − 1) a²; IoU = 2(√2−1) / (2 − 2(√2−1)) = 1/√2
    a = 10.0
    sq, rot = (7, 3, 0.0, a, a), (7, 3, math.pi / 4, a, a)
    inter = clip_convex(rectangle_corners(*sq), rectangle_corners(*rot))
    assert len(inter) == 8
    assert abs(polygon_area(inter)) == pytest.approx(2 * (math.sqrt(2) - 1) * a * a, rel=1e-12)
    assert rect_iou(sq, rot) == pytest.approx(1 / math.sqrt(2), abs=1e-12)
    assert not is_correct(rot, [sq])  # IoU 0.71 but 45° off


def test_rectangle_against_itself_turned_90_degrees():
    # 4 × 2 and the same turned by 90°: the overlap is the 2 × 2 centre square, IoU = 4 / (8 + 8 − 4) = 1/3
    assert rect_iou((0, 0, 0.2, 4, 2), (0, 0, 0.2 + math.pi / 2, 4, 2)) == pytest.approx(1 / 3, abs=1e-12)


def test_iou_around_one_quarter():
    # 10 × 10 squares shifted by d along u: IoU = (10 − d) / (10 + d), exactly 1/4 at d = 6
    base = (0, 0, 0, 10, 10)
    assert rect_iou(base, (6, 0, 0, 10, 10)) == pytest.approx(0.25, abs=1e-12)
    assert rect_iou(base, (5.99, 0, 0, 10, 10)) == pytest.approx(4.01 / 15.99, abs=1e-12)
    assert is_correct((5.99, 0, 0, 10, 10), [base])  # IoU 0.2508 > 0.25
    assert not is_correct((6.01, 0, 0, 10, 10), [base])  # IoU 0.2492
    # a 5 × 5 square inside a 10 × 10 one: IoU 25/100 = 0.25 exactly, which does not exceed 0.25
    assert rect_iou((0, 0, 0, 5, 5), base) == 0.25
    assert not is_correct((0, 0, 0, 5, 5), [base])
    assert is_correct((0, 0, 0, 5.1, 5.1), [base])


def test_iou_matches_a_fine_raster_on_random_rectangles():
    rng = np.random.default_rng(3)
    step = 0.05  # sample spacing, pixels; area error per rectangle ~ perimeter × step / 2
    for _ in range(12):
        a = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1.6, 1.6), rng.uniform(4, 14), rng.uniform(4, 14))
        b = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1.6, 1.6), rng.uniform(4, 14), rng.uniform(4, 14))
        g = np.arange(-14, 14, step) + step / 2
        uu, vv = np.meshgrid(g, g)

        def inside(r, uu=uu, vv=vv):
            u, v, t, w, l = r
            s = (uu - u) * math.cos(t) - (vv - v) * math.sin(t)
            q = (uu - u) * math.sin(t) + (vv - v) * math.cos(t)
            return (np.abs(s) <= w / 2) & (np.abs(q) <= l / 2)

        ia, ib = inside(a), inside(b)
        raster = (ia & ib).sum() / (ia | ib).sum()
        assert rect_iou(a, b) == pytest.approx(raster, abs=0.01)


def test_angle_difference_wraps_modulo_pi():
    assert angle_diff(89 * DEG, -89 * DEG) == pytest.approx(2 * DEG, abs=1e-12)
    assert angle_diff(0.0, math.pi) == pytest.approx(0.0, abs=1e-12)
    assert angle_diff(0.0, math.pi / 2) == pytest.approx(math.pi / 2, abs=1e-12)
    assert angle_diff(10 * DEG, 190 * DEG) == pytest.approx(0.0, abs=1e-12)
    d = angle_diff(np.array([0.0, 0.3, -1.5]), np.array([3.0, 0.3 + math.pi, 1.5]))
    np.testing.assert_allclose(d, [math.pi - 3.0, 0.0, math.pi - 3.0], atol=1e-12)
    assert np.all((d >= 0) & (d <= math.pi / 2))


def test_angle_wrap_at_plus_minus_90_degrees_is_correct():
    gt = (50, 50, 89 * DEG, 40, 20)
    pred = (50, 50, -89 * DEG, 40, 20)  # the same grasp, 2° away across the wrap
    assert rect_iou(pred, gt) > 0.9
    assert is_correct(pred, [gt])


def test_thirty_degree_boundary():
    gt = (0, 0, 0.0, 20, 20)  # a square, so the IoU stays high (≥ 0.6) while the angle changes
    assert is_correct((0, 0, 29 * DEG, 20, 20), [gt])
    assert not is_correct((0, 0, 31 * DEG, 20, 20), [gt])
    assert not is_correct((0, 0, -31 * DEG, 20, 20), [gt])
    assert is_correct((0, 0, (180 - 29) * DEG, 20, 20), [gt])  # −29° modulo π
    assert rect_iou((0, 0, 31 * DEG, 20, 20), gt) > 0.6


def test_both_conditions_must_hold_for_the_same_ground_truth():
    # gt1 matches in angle only (far away), gt2 in IoU only (60° off): the prediction is wrong
    pred = (0, 0, 0.0, 10, 10)
    gts = [(100, 100, 0.0, 10, 10), (0, 0, 60 * DEG, 14, 14)]
    assert rect_iou(pred, gts[1]) > 0.25
    assert not is_correct(pred, gts)
    assert is_correct(pred, gts + [(1, 0, 0.1, 10, 10)])
    assert not is_correct(pred, np.zeros((0, 5)))


def test_top_k_and_evaluate_count_images():
    gt = np.array([[50, 50, 0.0, 30, 15]])
    wrong, right = (50, 50, 60 * DEG, 30, 15), (51, 50, 5 * DEG, 30, 15)
    assert not top_k_correct([wrong, right], gt, 1)
    assert top_k_correct([wrong, right], gt, 2)
    assert top_k_correct([right, wrong], gt, 1)
    with pytest.raises(ValueError):
        top_k_correct([right], gt, 0)
    s = evaluate(
        [
            ([right, wrong], gt),  # top-1 and top-k
            ([wrong, right], gt),  # top-k only
            ([wrong, wrong], gt),  # neither
            (np.zeros((0, 5)), gt),  # no prediction: wrong
            ([right], np.zeros((0, 5))),  # no ground truth: not scored
        ],
        k=2,
    )
    assert s == RectangleMetricSummary(images=4, top1_correct=1, topk_correct=2, k=2, no_prediction=1,
                                       no_ground_truth=1)
    assert s.top1_accuracy == 0.25 and s.topk_accuracy == 0.5
    assert "top-1 1/4" in str(s) and "top-2 2/4" in str(s)
    assert math.isnan(evaluate([]).top1_accuracy)


def test_bad_rectangle_shapes_are_rejected():
    with pytest.raises(ValueError, match="one row"):
        rect_iou((0, 0, 0, 1), (0, 0, 0, 1, 1))
    with pytest.raises(ValueError, match=r"\(N, 5\)"):
        is_correct((0, 0, 0, 1, 1), np.zeros((3, 4)))


def test_every_public_name_of_grasp_sim_data_imports():
    import grasp_sim.data as data

    assert len(set(data.__all__)) == len(data.__all__)
    for name in data.__all__:
        assert getattr(data, name) is not None, name
