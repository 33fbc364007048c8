"""Figures of motion data (matplotlib, written to files).

* :func:`plot_gait_minutes`: minutes of data per gait, the paper's Fig. 2.
* :func:`plot_clip`: one retargeted clip: source toes (mapped onto the robot) against the robot's feet,
  height over time and seen from above, the joint curves (hip red, thigh blue, knee green as in the
  paper's Fig. 5), and the root height and speed with the gait labels.

The source of a clip is found from ``MotionClip.source``: a keypoint file that still exists (or a
``<file>[start:stop]`` piece of one, as retarget_files names the non-lying segments), or a
``synthetic:<recipe>:seed<k>`` clip, which is regenerated; mirrored clips are mirrored back.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vqloco import robot as robot_lib  # noqa: E402
from vqloco import robots  # noqa: E402
from vqloco.motion import clip as clip_lib  # noqa: E402
from vqloco.motion import keypoints as kp_lib  # noqa: E402
from vqloco.motion import labels as labels_lib  # noqa: E402
from vqloco.motion import mirror as mirror_lib  # noqa: E402
from vqloco.motion import retarget as rt  # noqa: E402
from vqloco.motion import synthetic  # noqa: E402

ClipsLike = str | os.PathLike | Sequence[clip_lib.MotionClip]
_LEG_COLOURS = ("tab:red", "tab:blue", "tab:orange", "tab:green")
_PART_COLOURS = ("red", "blue", "green")  # hip, thigh, knee


def _clips(clips: ClipsLike) -> list[clip_lib.MotionClip]:
  if isinstance(clips, (str, os.PathLike)):
    return clip_lib.read_clips_file(clips)[0]
  return list(clips)


def _save(fig, out: str | os.PathLike) -> Path:
  out = Path(out)
  out.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(out, dpi=120)
  plt.close(fig)
  return out


def plot_gait_minutes(clips: ClipsLike, out: str | os.PathLike, title: str | None = None) -> Path:
  """Bar chart of minutes per gait (GAITS order) over ``clips`` (a clips .npz path or MotionClips)."""
  minutes = labels_lib.gait_minutes(_clips(clips))
  fig, ax = plt.subplots(figsize=(5, 3.2))
  bars = ax.bar(list(minutes), list(minutes.values()), color="tab:blue")
  ax.bar_label(bars, fmt="%.2f")
  ax.set_ylim(0.0, 1.15 * max(max(minutes.values()), 1e-3))
  ax.set_xlabel("gait")
  ax.set_ylabel("duration (min)")
  ax.set_title(title or f"motion data: {sum(minutes.values()):.1f} min")
  fig.tight_layout()
  return _save(fig, out)


def find_source(clip: clip_lib.MotionClip) -> tuple[kp_lib.KeypointClip | None, bool]:
  """(source keypoints or None when they cannot be found, whether the clip is their mirror image)."""
  source = clip.source
  mirrored = source.endswith(" (mirrored)")
  source = source.removesuffix(" (mirrored)")
  match = re.fullmatch(r"synthetic:(\w+):seed(-?\d+)", source)
  if match and match.group(1) in synthetic.RECIPES:
    return synthetic.generate_clip(match.group(1), int(match.group(2))), mirrored
  if Path(re.sub(r"\[\d+:\d+\]$", "", source)).is_file():  # a file, or a piece of one (file[start:stop])
    return kp_lib.read_keypoint_source(source), mirrored
  return None, mirrored


def source_toes_on_robot(
    clip: clip_lib.MotionClip, source: kp_lib.KeypointClip, mirrored: bool, retargeter: rt.Retargeter
) -> tuple[np.ndarray, np.ndarray]:
  """The source toes mapped onto the robot as the retargeting did: (scaled toes [T, 4, 3], contacts
  [T, 4]). The leg ratio is recovered from the clip (its root path is the source's scaled by it); the
  standing offsets are re-estimated from this source alone."""
  centre, _ = kp_lib.compute_body_frames(source, retargeter.config.neck_weight)
  root = mirror_lib.mirror_positions(clip.root_pos) if mirrored else clip.root_pos
  src_len = np.linalg.norm(np.diff(centre[:, :2], axis=0), axis=1).sum()
  scaling = rt.estimate_scaling([source], retargeter.legs, retargeter.config)
  if src_len > 0.2:
    ratio = np.linalg.norm(np.diff(root[:, :2], axis=0), axis=1).sum() / src_len
    scaling = dataclasses.replace(scaling, leg_ratio=float(ratio))
  ft = rt.compute_foot_targets(source, retargeter.legs, scaling, retargeter.config)
  toes, contact = ft.scaled, ft.contact
  if mirrored:
    toes, contact = mirror_lib.mirror_feet(toes), contact[:, [1, 0, 3, 2]]
  return toes, contact


def _gait_band(ax, gait: np.ndarray, time: np.ndarray) -> None:
  """Shades the time axis by gait label."""
  colours = plt.get_cmap("tab10")
  for g, name in enumerate(clip_lib.GAITS):
    for start, stop in kp_lib.find_runs(gait == g, True):
      ax.axvspan(time[start], time[min(stop, len(time) - 1)], color=colours(g), alpha=0.15, lw=0)
    ax.plot([], [], color=colours(g), alpha=0.4, lw=6, label=name)


def plot_clip(
    clips: ClipsLike,
    name: str,
    out: str | os.PathLike,
    source: str | os.PathLike | kp_lib.KeypointClip | None = None,
    robot: robot_lib.RobotModel | None = None,
) -> Path:
  """Figure of clip ``name`` of ``clips`` (a clips .npz path or MotionClips) written to ``out``.

  Args:
    clips: the library.
    name: the clip to plot.
    out: image path (.png, .pdf, ...).
    source: the clip's source keypoints (file or KeypointClip); default: found from ``clip.source``
      (:func:`find_source`). Without one, only the robot's side is drawn.
    robot: the robot (default: the clip's, vqloco.robot.make_robot).
  """
  by_name = {c.name: c for c in _clips(clips)}
  if name not in by_name:
    raise ValueError(f"no clip {name!r} in {clips if isinstance(clips, (str, os.PathLike)) else 'the clips'}; has {sorted(by_name)}")
  clip = by_name[name]
  retargeter = rt.make_retargeter(robot or robot_lib.make_robot(spec=clip.robot))
  if isinstance(source, (str, os.PathLike)):
    source, mirrored = kp_lib.read_keypoints(source), False
  elif source is None:
    source, mirrored = find_source(clip)
  else:
    mirrored = False
  feet = retargeter.feet_fn(clip.root_pos, clip.root_quat, clip.joint_pos)
  toes = contact = None
  if source is not None and source.num_frames == clip.num_frames:
    toes, contact = source_toes_on_robot(clip, source, mirrored, retargeter)
  time = np.arange(clip.num_frames) / clip.fps
  fig, axes = plt.subplots(4, 1, figsize=(10, 11), gridspec_kw={"height_ratios": [1, 1.3, 1, 0.8]})
  _plot_heights(axes[0], time, feet, toes, contact)
  _plot_top_view(axes[1], clip, feet, toes, contact)
  _plot_joints(axes[2], time, clip)
  _plot_root(axes[3], time, clip)
  fig.suptitle(f"{clip.name}  ({clip.source})", fontsize=9)
  fig.tight_layout()
  return _save(fig, out)


def _plot_heights(ax, time, feet, toes, contact) -> None:
  for i, leg in enumerate(kp_lib.LEGS):
    ax.plot(time, feet[:, i, 2], color=_LEG_COLOURS[i], lw=1.2, label=f"robot {leg}")
    if toes is not None:
      ax.plot(time, toes[:, i, 2], color=_LEG_COLOURS[i], lw=0.8, ls="--", label=f"source {leg}")
      ax.fill_between(time, -0.01 * (i + 1), -0.01 * i, where=contact[:, i], color=_LEG_COLOURS[i], lw=0)
  ax.set_ylabel("foot height (m)\nbars: source contact")
  ax.legend(fontsize=6, ncol=4, loc="upper right")


def _plot_top_view(ax, clip, feet, toes, contact) -> None:
  ax.plot(clip.root_pos[:, 0], clip.root_pos[:, 1], color="k", lw=1, label="root")
  for i, leg in enumerate(kp_lib.LEGS):
    ax.plot(feet[:, i, 0], feet[:, i, 1], color=_LEG_COLOURS[i], lw=0.6, label=f"robot {leg}")
    if toes is not None:
      ax.scatter(toes[contact[:, i], i, 0], toes[contact[:, i], i, 1], s=2, color=_LEG_COLOURS[i], marker="x")
  ax.set_aspect("equal", adjustable="datalim")
  ax.set_xlabel("x (m)")
  ax.set_ylabel("y (m)\ncrosses: source stance toes")
  ax.legend(fontsize=6, ncol=5, loc="upper right")


def _plot_joints(ax, time, clip) -> None:
  spec = robots.get_spec(clip.robot)
  parts = spec.joints_per_leg
  for j, name in enumerate(spec.joint_names):
    front_left = j // parts == 1
    ax.plot(time, clip.joint_pos[:, j], color=_PART_COLOURS[j % parts], lw=1.2 if front_left else 0.4,
            alpha=1.0 if front_left else 0.35, label=name if front_left else None)
  ax.set_ylabel(f"joint angle (rad)\nbold: {spec.legs[1]} leg")
  ax.legend(fontsize=6, ncol=3, loc="upper right")


def _plot_root(ax, time, clip) -> None:
  speed, _ = labels_lib.compute_root_speed(clip)
  ax.plot(time, clip.root_pos[:, 2], color="k", label="root height (m)")
  ax.plot(time, speed / 10.0, color="tab:purple", label="speed / 10 (m/s)")
  _gait_band(ax, clip.gait, time)
  ax.legend(fontsize=6, ncol=7, loc="upper right")
  ax.set_xlabel("time (s)")
  ax.set_ylim(bottom=0.0)
