"""Analysis of trained policies: codebook usage, perplexity, PCA / t-SNE of the codes, code transitions,
and rollouts of the frozen decoder under hand-picked code sequences (see experiments/codebook.ipynb)."""

from vqloco.analysis.codebook import (
    UNUSED,
    Projection,
    Segments,
    code_segments,
    dominant_gait,
    most_common_transitions,
    pca_2d,
    summarize_by_gait,
    summarize_usage,
    switch_rate,
    transition_counts,
    tsne_2d,
    tsne_available,
    usage_by_gait,
    usage_histogram,
)
from vqloco.analysis.plots import GAIT_COLORS, plot_code_rollout, plot_pca, plot_transitions, plot_usage
from vqloco.analysis.rollouts import (
    AnalysisRun,
    CodeRollout,
    CodeTrace,
    collect_codes,
    decoder_env_config,
    load_analysis_run,
    make_code_rollout,
    make_decoder_rollout,
    render_rollout,
    rollout_code_sequence,
)

__all__ = [
    "UNUSED", "Projection", "Segments", "code_segments", "dominant_gait", "most_common_transitions",
    "pca_2d", "summarize_by_gait", "summarize_usage", "switch_rate", "transition_counts", "tsne_2d",
    "tsne_available", "usage_by_gait", "usage_histogram",
    "GAIT_COLORS", "plot_code_rollout", "plot_pca", "plot_transitions", "plot_usage",
    "AnalysisRun", "CodeRollout", "CodeTrace", "collect_codes", "decoder_env_config", "load_analysis_run",
    "make_code_rollout", "make_decoder_rollout", "render_rollout", "rollout_code_sequence",
]
