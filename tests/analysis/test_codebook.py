"""Codebook statistics against hand-computed values, and the figures on synthetic data."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest

from vqloco import analysis
from vqloco.motion.clip import GAITS


def test_usage_histogram_and_per_gait_counts():
  np.testing.assert_array_equal(analysis.usage_histogram(np.array([0, 2, 2, 3]), 5), [1, 0, 2, 1, 0])
  # code 0 once in stand (gait 0); code 1 twice and code 2 once in walk (gait 1).
  counts = analysis.usage_by_gait(np.array([0, 1, 1, 2]), np.array([0, 1, 1, 1]), 3)
  assert counts.shape == (len(GAITS), 3)
  np.testing.assert_array_equal(counts[:2], [[1, 0, 0], [0, 2, 1]])
  assert counts[2:].sum() == 0


@pytest.mark.parametrize("codes, message", [
    (np.array([0, 5]), r"\[0, 5\)"),  # 5 is out of range for K = 5
    (np.array([0.0, 1.0]), "integers"),
    (np.zeros((2, 2), int), "1-D"),
])
def test_bad_codes_raise(codes, message):
  with pytest.raises(ValueError, match=message):
    analysis.usage_histogram(codes, 5)


def test_usage_by_gait_needs_equal_lengths():
  with pytest.raises(ValueError, match="same length"):
    analysis.usage_by_gait(np.array([0, 1]), np.array([0]), 3)


def test_perplexity_and_dead_codes_of_known_histograms():
  # Two codes used equally: entropy ln 2, perplexity 2; two of four codes never used.
  stats = analysis.summarize_usage(np.array([2, 2, 0, 0]))
  assert stats["perplexity"] == pytest.approx(2.0, rel=1e-6)
  assert (stats["dead_codes"], stats["usage"], stats["codes_used"], stats["steps"]) == (2, 0.5, 2, 4)
  # p = (1/4, 1/4, 1/2): H = 2 (1/4) ln 4 + (1/2) ln 2 = 1.5 ln 2, perplexity 2^1.5.
  assert analysis.summarize_usage(np.array([1, 1, 2]))["perplexity"] == pytest.approx(2**1.5, rel=1e-6)
  assert analysis.summarize_usage(np.array([0, 7, 0]))["perplexity"] == pytest.approx(1.0)


def test_summary_per_gait_keeps_gaits_with_steps():
  counts = np.zeros((len(GAITS), 4), int)
  counts[GAITS.index("walk")] = [3, 3, 3, 3]
  counts[GAITS.index("jump")] = [0, 5, 0, 0]
  stats = analysis.summarize_by_gait(counts)
  assert set(stats) == {"walk", "jump"}
  assert stats["walk"]["perplexity"] == pytest.approx(4.0, rel=1e-6)
  assert stats["jump"]["perplexity"] == pytest.approx(1.0) and stats["jump"]["dead_codes"] == 3


def test_dominant_gait_marks_unused_codes():
  counts = np.array([[3, 0, 1], [1, 0, 1]])  # code 1 unused; code 2 tied: the first gait wins
  np.testing.assert_array_equal(analysis.dominant_gait(counts), [0, analysis.UNUSED, 0])


def test_pca_of_known_points():
  # Points a_i u + b_i v on orthonormal axes u = (1, 2)/sqrt5, v = (-2, 1)/sqrt5, a = (-3, -1, 1, 3),
  # b = (1, -1, -1, 1) (both zero-mean), shifted by (5, -7). Variances: sum a^2 = 20, sum b^2 = 4.
  u, v = np.array([1.0, 2.0]) / math.sqrt(5), np.array([-2.0, 1.0]) / math.sqrt(5)
  a, b = np.array([-3.0, -1.0, 1.0, 3.0]), np.array([1.0, -1.0, -1.0, 1.0])
  points = a[:, None] * u + b[:, None] * v + np.array([5.0, -7.0])
  proj = analysis.pca_2d(points)
  np.testing.assert_allclose(proj.explained_variance, [20 / 24, 4 / 24], rtol=1e-12)
  # Sign rule: the largest loading is made positive: u's (+0.89) keeps a; v's (-0.89) flips b.
  np.testing.assert_allclose(proj.points, np.stack([a, -b], axis=1), atol=1e-12)


def test_pca_handles_one_dimensional_codes_and_rejects_a_single_code():
  proj = analysis.pca_2d(np.array([[0.0], [2.0], [4.0]]))
  np.testing.assert_allclose(proj.points, [[-2.0, 0.0], [0.0, 0.0], [2.0, 0.0]])
  np.testing.assert_allclose(proj.explained_variance, [1.0, 0.0])
  with pytest.raises(ValueError, match="K >= 2"):
    analysis.pca_2d(np.zeros((1, 4)))


def test_tsne_is_optional():
  codes = np.random.default_rng(0).normal(size=(12, 3))
  result = analysis.tsne_2d(codes)
  if not analysis.tsne_available():
    assert result is None
  else:
    assert result.points.shape == (12, 2)


def test_transition_counts_of_a_known_sequence():
  # Pairs of [1, 1, 2, 0, 2]: (1,1), (1,2), (2,0), (0,2).
  counts = analysis.transition_counts(np.array([1, 1, 2, 0, 2]), 3)
  np.testing.assert_array_equal(counts, [[0, 0, 1], [0, 1, 1], [1, 0, 0]])
  assert counts.sum() == 4


def test_most_common_transitions():
  # Pairs of [0, 1, 0, 1, 0, 2, 2]: (0,1) x2, (1,0) x2, (0,2) x1, (2,2) x1.
  counts = analysis.transition_counts(np.array([0, 1, 0, 1, 0, 2, 2]), 3)
  assert analysis.most_common_transitions(counts) == [(0, 1, 2), (1, 0, 2), (0, 2, 1)]
  assert analysis.most_common_transitions(counts, top=4, include_self=True)[-1] == (2, 2, 1)
  assert analysis.most_common_transitions(counts, top=1) == [(0, 1, 2)]
  with pytest.raises(ValueError, match="square"):
    analysis.most_common_transitions(np.zeros((2, 3)))


def test_code_segments_and_switch_rate():
  seg = analysis.code_segments(np.array([5, 5, 7, 7, 7, 5]))
  np.testing.assert_array_equal(seg.code, [5, 7, 5])
  np.testing.assert_array_equal(seg.start, [0, 2, 5])
  np.testing.assert_array_equal(seg.length, [2, 3, 1])
  assert analysis.code_segments(np.array([], int)).code.size == 0
  # One switch over 3 intervals of 0.5 s: 1 / 1.5 s.
  assert analysis.switch_rate(np.array([0, 0, 1, 1]), 0.5) == pytest.approx(2 / 3)
  assert analysis.switch_rate(np.array([3]), 0.5) == 0.0


def test_figures_on_synthetic_data():
  rng = np.random.default_rng(0)
  codes = rng.integers(0, 6, size=60)
  gaits = np.repeat([0, 1, 2], 20)
  counts = analysis.usage_by_gait(codes, gaits, 16)
  perplexity = analysis.summarize_usage(counts.sum(axis=0))["perplexity"]
  fig = analysis.plot_usage(counts)
  assert f"perplexity {perplexity:.2f}" in fig.axes[0].get_title()
  assert "10 dead" in fig.axes[0].get_title()  # codes 6..15 never drawn
  plt.close(fig)
  fig = analysis.plot_usage(counts, top=4)
  assert len(fig.axes[0].get_xticklabels()) == 4
  plt.close(fig)
  fig = analysis.plot_pca(analysis.pca_2d(rng.normal(size=(16, 4))), analysis.dominant_gait(counts))
  labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
  assert labels[0] == "unused (10)" and sum(int(t.split("(")[1][:-1]) for t in labels) == 16
  plt.close(fig)
  fig = analysis.plot_transitions(codes, gaits, 1 / 30, top=4, title="toy")
  assert fig.axes[1].get_images()[0].get_array().shape == (4, 4)
  assert fig.axes[0].get_title().startswith("toy:")
  plt.close(fig)
