"""Synthetic multi-flight aerial surveys with exact ground truth, and the simulated backbone.

    import g3ar.synth
    survey = g3ar.synth.make_scene("small", seed=1, out="data/small")   # renders the dataset
    survey = g3ar.synth.make_scene("tiny", image_width=320, image_height=240,
                                   scene={"trees_per_hectare": 10})    # overrides, no files

The dataset layout is the one `g3ar run` reads (docs/formats.md, "Dataset layout"):
images/<flight>/<frame>.jpg, metadata.csv, gt/ (COLMAP text model, points.ply, survey.json,
optional depth/*.npy).
"""

from __future__ import annotations

import os
from typing import Any, Optional, Union

from ._core import (DatasetWriteOptions, SimulatedBackbone, SimulatedBackboneOptions,
                    SurveyOptions, SyntheticSurvey)

__all__ = ["make_scene", "simulated_backbone", "PRESETS"]

PRESETS = tuple(SurveyOptions.preset_names())


def make_scene(preset: str = "tiny", seed: int = 0, out: Optional[Union[str, os.PathLike]] = None, *,
               depth_maps: bool = False, jpeg_quality: int = 92, point_spacing: float = 1.0,
               num_threads: int = -1, **overrides: Any) -> SyntheticSurvey:
    """Builds a survey from a preset (tiny | small | city | large | xlarge) and optional overrides of
    SurveyOptions fields (nested `scene` and `render` accept dicts); with `out`, renders and writes
    the dataset folder there. Returns the SyntheticSurvey (ground truth, renderer, collection)."""
    options = SurveyOptions.preset_options(preset, seed)
    if overrides:
        options.mergefrom(overrides)
    survey = SyntheticSurvey.make(options)
    if out is not None:
        write = DatasetWriteOptions(depth_maps=depth_maps, jpeg_quality=jpeg_quality,
                                    point_spacing=point_spacing, num_threads=num_threads)
        survey.write_dataset(os.fspath(out), write)
    return survey


def simulated_backbone(survey: SyntheticSurvey, preset: str = "pi3", **overrides: Any) -> SimulatedBackbone:
    """A SimulatedBackbone with the error model of `preset` (exact | vggt | pi3 | da3)."""
    options = SimulatedBackboneOptions.preset(preset)
    if overrides:
        options.mergefrom(overrides)
    return SimulatedBackbone(survey, options)
