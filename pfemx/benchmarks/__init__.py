"""Scene builders for the validation benchmarks (shared by demos, tests and ``bench/``)."""

from .cook import COOK_REFERENCE, cook_scene

__all__ = ["COOK_REFERENCE", "cook_scene"]
