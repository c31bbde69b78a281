"""Grasp refinement on a synthetic height map (1 px = 1 mm): re-centring, re-sizing, finger-landing rejection."""

import math

import numpy as np

from grasp_sim.grasping.refine import refine_grasp
from grasp_sim.grasping.selection import GripperGeometry
from grasp_sim.grasping.types import ImageGrasp

PX_PER_M = 1000.0
GRIPPER = GripperGeometry(stroke=0.085, pad_length=0.0375, pad_width=0.022)


def _table(h=200, w=300):
    return np.zeros((h, w))


def test_recentres_and_resizes_on_the_object():
    hm = _table()
    hm[80:120, 100:140] = 0.05  # a 40 mm x 40 mm block, 50 mm tall, centre (119.5, 99.5)
    g = ImageGrasp(u=110.0, v=100.0, theta=0.0, width_px=70.0, quality=0.9)  # off-centre, too wide
    r = refine_grasp([g], hm, PX_PER_M, GRIPPER)
    assert r is not None
    assert abs(r.u - 119.5) <= 0.5 and abs(r.v - 100.0) <= 0.5
    assert abs(r.width_px - 40.0) <= 1.0
    assert r.quality == g.quality


def test_rejects_fingers_landing_on_a_neighbour_then_turns():
    hm = _table()
    hm[80:120, 100:140] = 0.05
    hm[60:140, 145:160] = 0.05  # a tall neighbour 5 mm to the right: no room for the right finger
    g = ImageGrasp(u=119.5, v=99.5, theta=0.0, width_px=40.0, quality=1.0)
    r = refine_grasp([g], hm, PX_PER_M, GRIPPER)
    assert r is not None
    # closing along u is blocked; the refined grasp closes across v (theta = +-90 deg) instead
    assert abs(abs(r.theta) - math.pi / 2) < 1e-6


def test_rejects_objects_wider_than_the_stroke_and_empty_table():
    hm = _table()
    hm[40:160, 60:240] = 0.03  # 180 mm x 120 mm: wider than 85 mm both ways
    g = ImageGrasp(u=150.0, v=100.0, theta=0.0, width_px=60.0, quality=1.0)
    assert refine_grasp([g], hm, PX_PER_M, GRIPPER) is None
    assert refine_grasp([g], _table(), PX_PER_M, GRIPPER) is None


def test_a_ring_seen_from_above_is_grasped_by_its_outline_or_wall():
    hm = _table()
    vv, uu = np.mgrid[0:200, 0:300]
    r = np.hypot(uu - 150, vv - 100)
    hm[(r >= 20) & (r <= 30)] = 0.019  # a tape roll: 60 mm outside, 40 mm hole, 19 mm tall
    g = ImageGrasp(u=150.0, v=100.0, theta=0.3, width_px=64.0, quality=1.0)  # peak in the hole
    out = refine_grasp([g], hm, PX_PER_M, GRIPPER)
    assert out is not None
    assert out.width_px <= 61.0  # a wall (10 mm) or the outline (60 mm), never wider than the ring


# --- empty jaws: noise specks on bare table are not objects --------------------------------------------------------
# The RealSense D435 model's depth noise on the table at its 0.7 m camera height: 1.8 mm std per pixel
# (grasp_sim.world.noise.RealSenseNoise().depth_std(0.7)); 0.3% of table pixels read 5 mm or more.
TABLE_NOISE_STD = 0.0018


def _noisy_table(seed, h=200, w=300):
    return np.random.default_rng(seed).normal(0.0, TABLE_NOISE_STD, (h, w))


def _peaks_on_table(n=5):
    """n candidates with a tiny width, as a network fooled by the table texture proposes them."""
    return [
        ImageGrasp(u=60.0 + 45.0 * i, v=100.0, theta=0.4 * i, width_px=2.0, quality=1.0 - 0.1 * i) for i in range(n)
    ]


def test_specks_of_depth_noise_are_not_objects():
    hm = _table()
    rng = np.random.default_rng(0)
    # 40 specks of 1-3 px, 2-4 mm high (below the object threshold), spread over the table
    for _ in range(40):
        n = int(rng.integers(1, 4))
        v, u = int(rng.integers(10, 190)), int(rng.integers(10, 290))
        hm[v, u : u + n] = rng.uniform(0.002, 0.004)
    cands = _peaks_on_table()
    assert refine_grasp(cands, hm, PX_PER_M, GRIPPER) is None
    # and specks of 1-3 px, 6-9 mm high (a 3-5 std noise pixel, above the threshold) on every candidate's closing
    # line, 4 to 20 px from the peak: the refinement before the support test closed the jaws on these
    for i, g in enumerate(cands):
        t = 4 + 4 * i
        u, v = int(round(g.u + t * math.cos(g.theta))), int(round(g.v - t * math.sin(g.theta)))
        hm[v, u : u + 1 + i % 3] = 0.006 + 0.0007 * i
    assert refine_grasp(cands, hm, PX_PER_M, GRIPPER) is None


def test_a_noisy_bare_table_gives_no_grasp():
    # Every pixel noisy: ~180 pixels per image at 5 mm or more, scattered; the refinement before the pad-width
    # support test accepted one of them in every one of these images.
    for seed in range(10):
        assert refine_grasp(_peaks_on_table(), _noisy_table(seed), PX_PER_M, GRIPPER) is None, seed


def test_a_patch_lower_than_the_object_threshold_is_rejected():
    hm = _table()
    hm[80:120, 130:170] = 0.002  # 40 mm x 40 mm, 2 mm high: a label, a shadow in the depth, not an object
    g = ImageGrasp(u=150.0, v=100.0, theta=0.0, width_px=30.0, quality=1.0)
    assert refine_grasp([g], hm, PX_PER_M, GRIPPER) is None


def test_a_thin_strip_is_kept_at_its_width():
    # 8 mm wide, 20 mm tall, 120 mm long (a pencil, a ruler on edge): thinner than any catalogue object's grasp
    # width (the mug's 12 mm handle) but far wider than a speck; closed across, on a clean and on a noisy table
    for hm in (_table(), _noisy_table(1)):
        hm[40:160, 146:154] += 0.02
        g = ImageGrasp(u=145.0, v=100.0, theta=0.0, width_px=20.0, quality=1.0)
        r = refine_grasp([g], hm, PX_PER_M, GRIPPER)
        assert r is not None
        assert abs(r.width_px - 8.0) <= 1.0  # +-1 px (1 mm): the run's ends are whole pixels
        assert abs(r.u - 149.5) <= 0.5 and abs(r.v - 100.0) <= 0.5


def test_a_low_flat_object_in_noise_is_measured_whole():
    # The wrench: 37 mm wide and only 7 mm tall, so 13% of its pixels read below 5 mm; the run bridges those dips.
    widths = []
    for seed in range(10):
        hm = _noisy_table(seed)
        hm[30:170, 131:168] += 0.007
        r = refine_grasp([ImageGrasp(u=150.0, v=100.0, theta=0.0, width_px=40.0, quality=1.0)], hm, PX_PER_M, GRIPPER)
        assert r is not None, seed
        widths.append(r.width_px)
    # most images measure all 37 px; a dip of 3 or more pixels in a row near an edge (0.2% a pixel) loses a few
    # (over 200 seeds: median 37, 5th percentile 34, least 26), never half the wrench as a split run did
    assert np.median(widths) >= 36.0 and min(widths) >= 25.0, widths


def test_a_sliver_narrower_than_the_width_floor_is_rejected():
    hm = _table()
    hm[40:160, 150:152] = 0.02  # 2 px (2 mm) wide, under the whole pad: narrower than MIN_OBJECT_WIDTH (2.5 mm)
    g = ImageGrasp(u=150.0, v=100.0, theta=0.0, width_px=10.0, quality=1.0)
    assert refine_grasp([g], hm, PX_PER_M, GRIPPER) is None
    hm[40:160, 152] = 0.02  # 3 px: kept
    r = refine_grasp([g], hm, PX_PER_M, GRIPPER)
    assert r is not None and abs(r.width_px - 3.0) <= 1e-9


def test_an_object_narrower_than_a_pad_across_the_closing_line_is_rejected():
    # The support test asks for an object under the pad's whole width (22 mm): an 8 mm x 8 mm post (3x the
    # largest noise speck, but a third of a pad) is not one; the same post 24 mm long across the jaws is.
    hm = _table()
    hm[96:104, 146:154] = 0.02
    g = ImageGrasp(u=150.0, v=100.0, theta=0.0, width_px=12.0, quality=1.0)
    assert refine_grasp([g], hm, PX_PER_M, GRIPPER) is None
    hm[88:112, 146:154] = 0.02
    r = refine_grasp([g], hm, PX_PER_M, GRIPPER)
    assert r is not None and abs(r.width_px - 8.0) <= 1e-9
