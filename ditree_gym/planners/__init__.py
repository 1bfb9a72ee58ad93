"""Planners and their agents. This release holds the preset loader; the planners follow."""

from ditree_gym.planners.presets import PresetError, list_presets, load_preset

__all__ = ["PresetError", "list_presets", "load_preset"]
