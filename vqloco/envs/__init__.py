"""Batched MJX environments: the PD physics core (base) and, later, the imitation and gait envs."""

from vqloco.envs.base import PDParams, Physics, make_data, make_physics, step_action, step_pd

__all__ = ["PDParams", "Physics", "make_data", "make_physics", "step_action", "step_pd"]
