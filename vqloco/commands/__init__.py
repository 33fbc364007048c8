"""Commands that drive the stage-2 env's targets: the paper's tracked stick and scripted stick paths."""

from vqloco.commands.stick import (
    MARKER_COLUMNS,
    SCRIPTED_PATHS,
    StickCommand,
    StickConfig,
    classify_heights,
    compute_direction_speed,
    estimate_velocity,
    load_marker_trajectory,
    load_stick_commands,
    resample_markers,
    scripted_markers,
    stick_commands,
)

__all__ = [
    "MARKER_COLUMNS", "SCRIPTED_PATHS", "StickCommand", "StickConfig", "classify_heights",
    "compute_direction_speed", "estimate_velocity", "load_marker_trajectory", "load_stick_commands",
    "resample_markers", "scripted_markers", "stick_commands",
]
