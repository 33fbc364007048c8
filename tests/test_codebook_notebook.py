"""experiments/codebook.ipynb runs headless on a tiny stage-1 run and prints/saves the expected numbers."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from vqloco import analysis

from tests.analysis.tiny_run import tiny_run_dir

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK = Path(__file__).resolve().parent.parent / "experiments" / "codebook.ipynb"
CODE_STEPS = 10


def test_notebook_is_stored_without_outputs():
  nb = nbformat.read(NOTEBOOK, as_version=4)
  code = [c for c in nb.cells if c.cell_type == "code"]
  assert code and all(c.outputs == [] and c.execution_count is None for c in code)
  assert "VQLOCO_RUN_DIR" in code[0].source


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
  """(text of every output, number of PNG outputs, the results folder) of one headless run."""
  run_dir = tiny_run_dir(tmp_path_factory)
  out = tmp_path_factory.mktemp("codebook_out")
  nb = nbformat.read(NOTEBOOK, as_version=4)
  with pytest.MonkeyPatch.context() as mp:  # the kernel inherits this environment
    mp.setenv("VQLOCO_RUN_DIR", str(run_dir))
    mp.setenv("VQLOCO_MAX_SECONDS", "30")  # longer than the clips: whole episodes
    mp.setenv("VQLOCO_CODE_STEPS", str(CODE_STEPS))
    mp.setenv("VQLOCO_ANALYSIS_OUT", str(out))
    mp.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(out)}}).execute()
  texts, images = [], 0
  for cell in nb.cells:
    for output in cell.get("outputs", []):
      texts.append(output.get("text", ""))
      images += "image/png" in output.get("data", {})
  return "".join(texts), images, out


def _number(pattern: str, text: str) -> float:
  match = re.search(pattern, text)
  assert match, f"{pattern!r} not in the notebook output:\n{text}"
  return float(match.group(1))


def test_notebook_prints_the_codebook_numbers(executed):
  text, images, out = executed
  perplexity = _number(r"overall perplexity: ([\d.]+)", text)
  used = _number(r"codes used: (\d+)", text)
  dead = _number(r"dead codes: (\d+) of 256", text)
  steps = _number(r"codes used: \d+, dead codes: \d+ of 256, steps: (\d+)", text)
  assert 1.0 <= perplexity <= used + 1e-3 and used + dead == 256
  clip_steps = [int(n) for n in re.findall(r"_straight: (\d+) steps \(", text)]
  assert len(clip_steps) == 2 and sum(clip_steps) == steps  # both clips, every step counted once
  gait_steps = [int(n) for n in re.findall(r"codes, (\d+) steps", text)]
  assert sum(gait_steps) == steps  # the per-gait rows split the same steps
  first = _number(r"PCA explained variance: ([\d.]+)", text)
  second = _number(r"PCA explained variance: [\d.]+, ([\d.]+)", text)
  assert 0 < second <= first and first + second <= 1.0 + 1e-6
  assert ("t-SNE skipped" in text) == (not analysis.tsne_available())
  assert re.search(rf"fallen at \d+ of {2 * CODE_STEPS} steps", text)
  assert images >= 4  # usage, PCA, transitions, code rollout


def test_notebook_results_match_its_trace(executed):
  text, _, out = executed
  summary = json.loads((out / "summary.json").read_text())
  trace = np.load(out / "trace.npz")
  codes = trace["codes"][trace["valid"]]
  # Perplexity by hand from the saved codes: exp(-sum p ln p) of the usage histogram.
  p = np.bincount(codes, minlength=256) / codes.size
  p = p[p > 0]
  expected = float(np.exp(-np.sum(p * np.log(p))))
  assert summary["overall"]["perplexity"] == pytest.approx(expected, rel=1e-5)
  assert _number(r"overall perplexity: ([\d.]+)", text) == pytest.approx(expected, abs=6e-4)  # 3 decimals
  assert summary["overall"]["steps"] == codes.size
  assert len(summary["code_rollout"]["codes"]) == 2 and summary["code_rollout"]["steps_each"] == CODE_STEPS
  assert {p.name for p in out.glob("*.png")} >= {"usage.png", "pca.png", "transitions.png",
                                                 "code_rollout.png"}
