"""The shipped Social-PEC checkpoints, by name; without torch, so a scenario file can be checked
(its ``pedestrians.weights``) by the command line without loading the model."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from simcrowd.core.errors import DataError, UnknownNameError

WEIGHT_NAMES = ("eth", "hotel", "univ", "zara1", "zara2", "all")


def shipped_weights(fold: str) -> Path:
    """Path of the shipped Social-PEC weights trained for leave-one-out ``fold`` ('all': every scene)."""
    if fold not in WEIGHT_NAMES:
        raise UnknownNameError("weights", fold, WEIGHT_NAMES)
    path = Path(str(resources.files("simcrowd") / "weights" / f"social_pec_{fold}.safetensors"))
    if not path.is_file():
        raise DataError(f"{path}: shipped weights for {fold!r} are missing from this install")
    return path
