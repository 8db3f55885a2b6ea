"""The stages behind the CLI, one module each, in the order they run.

- :mod:`~artiaug.stages.ingest`: find a category's objects, group them by kinematic structure;
  demo objects where there is no dataset.
- :mod:`~artiaug.stages.decompose`: convex pieces per link, correspondence between objects.
- :mod:`~artiaug.stages.convert`: simulation-ready originals and their validation.
- :mod:`~artiaug.stages.train`: pre-training and fine-tuning the basis network.
- :mod:`~artiaug.stages.sync`: synchronized codes and their mixture per reference.
- :mod:`~artiaug.stages.sample`: drawing, composing, exporting, validating and correcting samples.
- :mod:`~artiaug.stages.correct`: correcting the rejected samples of an earlier run.
- :mod:`~artiaug.stages.augment`: every stage in order.
- :mod:`~artiaug.stages.dataset`: many categories at once, one index of their accepted assets.
- :mod:`~artiaug.stages.engine`: where the independent work runs (this process, a pool, Ray).
- :mod:`~artiaug.stages.evaluate`: ours and the baselines against held-out objects.

Each reads the previous stage's artefacts from the work folder
(``work/<Category>`` by default, names in :mod:`artiaug.io.workfolder`) and
writes its own; the CLI only parses options and prints what they return.
This module holds the progress callbacks they share.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable

import numpy as np

Progress = Callable[[str], None]
"""Called with the name of each item a stage finishes."""

Stages = Callable[[str, int | None], Progress]
"""Given a stage's name and its number of items (None: unknown), the :data:`Progress` callback to report them to."""


def quiet(stage: str, total: int | None) -> Progress:
    """The :data:`Stages` callback that shows nothing."""
    return lambda item: None


def seeded_rng(seed: int, *keys: str | int) -> np.random.Generator:
    """The stages' one way of seeding: a generator drawn from ``seed`` and ``keys`` (names, indices),
    so the same keys give the same stream whatever ran before and a resumed run draws what a whole
    run would have. Without keys it is ``np.random.default_rng(seed)``."""
    return np.random.default_rng([seed, *(zlib.crc32(str(k).encode()) for k in keys)])
