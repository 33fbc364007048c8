"""Matplotlib figures of the codebook analysis; every function returns a new pyplot ``Figure`` (close it
with ``plt.close(fig)`` outside a notebook). No backend is forced: headless machines get Agg by default.

Gaits have fixed colours (``GAIT_COLORS``, ``GAITS`` order); codes no step chose are grey.
"""

from __future__ import annotations

from typing import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from vqloco.analysis import codebook
from vqloco.analysis.rollouts import CodeRollout
from vqloco.motion.gaits import GAIT_COLORS, GAITS  # noqa: F401  (GAIT_COLORS re-exported)
from vqloco import robots

UNUSED_COLOR = "lightgrey"


def plot_usage(counts_by_gait: np.ndarray, top: int | None = None) -> Figure:
  """Stacked bar chart of code usage [G, K] per gait, overall perplexity in the title.

  Args:
    counts_by_gait: [G, K] steps per gait and code (:func:`vqloco.analysis.codebook.usage_by_gait`).
    top: show only the (at most ``top``) used codes, most used first (default: all codes in index order).
  """
  counts_by_gait = np.asarray(counts_by_gait)
  total = counts_by_gait.sum(axis=0)
  order = np.arange(total.size)
  if top:
    order = np.argsort(-total, kind="stable")[: min(top, max(1, int(np.sum(total > 0))))]
  fig, ax = plt.subplots(figsize=(10, 3.5), constrained_layout=True)
  x = np.arange(order.size)
  bottom = np.zeros(order.size)
  for g, row in enumerate(counts_by_gait):
    if row.sum() > 0:
      ax.bar(x, row[order], bottom=bottom, width=1.0, color=GAIT_COLORS[g], label=GAITS[g])
      bottom = bottom + row[order]
  stats = codebook.summarize_usage(total)
  ax.set_title(f"code usage: perplexity {stats['perplexity']:.2f}, {stats['codes_used']} of {total.size} "
               f"codes used, {int(stats['dead_codes'])} dead")
  ax.set_xlabel("code (by use)" if top else "code index")
  ax.set_ylabel("control steps")
  if top:
    step = max(1, order.size // 32)
    ax.set_xticks(x[::step], [str(k) for k in order[::step]], fontsize=7)
  ax.legend(fontsize=8)
  return fig


def plot_pca(projection: codebook.Projection, dominant: np.ndarray, title: str = "codebook PCA") -> Figure:
  """Scatter of the codes' 2-D projection, each coloured by the gait that used it most (unused: grey).

  Args:
    projection: codes in 2-D (:func:`vqloco.analysis.codebook.pca_2d` or ``tsne_2d``).
    dominant: [K] gait index per code, or -1 for unused codes (:func:`codebook.dominant_gait`).
    title: the axes' title.
  """
  points, dominant = np.asarray(projection.points), np.asarray(dominant)
  fig, ax = plt.subplots(figsize=(5, 4.5), constrained_layout=True)
  unused = dominant == codebook.UNUSED
  ax.scatter(points[unused, 0], points[unused, 1], s=10, c=UNUSED_COLOR, label=f"unused ({unused.sum()})")
  for g, name in enumerate(GAITS):
    m = dominant == g
    if m.any():
      ax.scatter(points[m, 0], points[m, 1], s=30, c=GAIT_COLORS[g], edgecolors="k", linewidths=0.5,
                 label=f"{name} ({m.sum()})")
  ev = projection.explained_variance
  if np.all(np.isfinite(ev)):
    ax.set_xlabel(f"PC 1 ({100 * ev[0]:.0f} % var)")
    ax.set_ylabel(f"PC 2 ({100 * ev[1]:.0f} % var)")
  ax.set_title(title)
  ax.legend(fontsize=8)
  return fig


def plot_transitions(
    sequence: np.ndarray, gaits: np.ndarray, control_dt: float, top: int = 20, title: str = ""
) -> Figure:
  """Code index over time (coloured by the reference's gait) and the transition matrix among used codes.

  Args:
    sequence: [T] code indices of one clip.
    gaits: [T] gait labels of the same steps.
    control_dt: control step, s.
    top: the matrix shows the ``top`` most used codes of the clip.
    title: figure title (e.g. the clip name).
  """
  sequence, gaits = np.asarray(sequence), np.asarray(gaits)
  fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 3.8), width_ratios=(2, 1), constrained_layout=True)
  t = np.arange(sequence.size) * control_dt
  for g, name in enumerate(GAITS):
    m = gaits == g
    if m.any():
      ax_t.scatter(t[m], sequence[m], s=8, c=GAIT_COLORS[g], label=name)
  ax_t.step(t, sequence, where="post", color="k", lw=0.4, alpha=0.5)
  rate = codebook.switch_rate(sequence, control_dt)
  ax_t.set(xlabel="time (s)", ylabel="code index", title=f"{title}: {rate:.1f} switches/s")
  ax_t.legend(fontsize=8)
  used = np.argsort(-np.bincount(sequence, minlength=int(sequence.max()) + 1), kind="stable")[:top]
  used = np.sort(used[np.bincount(sequence)[used] > 0])
  matrix = codebook.transition_counts(sequence, int(sequence.max()) + 1)[np.ix_(used, used)]
  ax_m.imshow(matrix, cmap="viridis")
  ax_m.set_xticks(range(used.size), [str(k) for k in used], fontsize=6, rotation=90)
  ax_m.set_yticks(range(used.size), [str(k) for k in used], fontsize=6)
  ax_m.set(xlabel="code at t + 1", ylabel="code at t", title="transition counts")
  return fig


def plot_code_rollout(
    rollout: CodeRollout, joints: Sequence[str] | None = None, robot: str = robots.DEFAULT_ROBOT
) -> Figure:
  """Trunk height, forward/lateral travel and chosen joint angles of a code-sequence rollout, with the
  code switches marked and the steps where the robot had fallen shaded.

  Args:
    rollout: :func:`vqloco.analysis.rollouts.rollout_code_sequence`'s result.
    joints: names of the joints to plot (the robot spec's; default: its first leg's).
    robot: the registered robot of the rollout (vqloco.robots).

  Raises:
    ValueError: an unknown joint name.
  """
  spec = robots.get_spec(robot)
  names = spec.joint_names
  joints = names[: spec.joints_per_leg] if joints is None else joints
  unknown = [j for j in joints if j not in names]
  if unknown:
    raise ValueError(f"unknown joint(s) {unknown}; joints are {list(names)}")
  t = np.arange(rollout.qpos.shape[0]) * rollout.control_dt
  fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, constrained_layout=True)
  axes[0].plot(t, rollout.root_pos[:, 2], color="k")
  axes[0].set_ylabel("trunk height (m)")
  axes[1].plot(t, rollout.root_pos[:, 0] - rollout.root_pos[0, 0], label="x")
  axes[1].plot(t, rollout.root_pos[:, 1] - rollout.root_pos[0, 1], label="y")
  axes[1].set_ylabel("travel (m)")
  axes[1].legend(fontsize=8)
  for name in joints:
    axes[2].plot(t, rollout.joint_pos[:, names.index(name)], label=name)
  axes[2].set(xlabel="time (s)", ylabel="joint angle (rad)")
  axes[2].legend(fontsize=8)
  segments = codebook.code_segments(rollout.codes)
  for ax in axes:
    for start in segments.start[1:]:
      ax.axvline(start * rollout.control_dt, color="grey", ls="--", lw=0.8)
    for step in np.flatnonzero(rollout.fallen):
      ax.axvspan((step + 1) * rollout.control_dt, (step + 2) * rollout.control_dt, color="red", alpha=0.08,
                 lw=0)
  labels = ", ".join(f"{k} x {n}" for k, n in zip(segments.code, segments.length))
  axes[0].set_title(f"decoder driven by codes (code x steps): {labels}"[:120])
  return fig
