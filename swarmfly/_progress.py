"""The progress bar of long runs: tqdm's, as a widget in Jupyter when ipywidgets is there."""

from __future__ import annotations

import warnings
from typing import Any


def tqdm(*args: Any, **kwargs: Any) -> Any:
    """``tqdm.auto.tqdm(*args, **kwargs)``, without the warning ``tqdm.auto`` gives in a
    notebook kernel when ipywidgets is not installed (it then falls back to a text bar,
    which is what we want: ipywidgets is not a dependency)."""
    from tqdm import TqdmWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TqdmWarning)
        from tqdm.auto import tqdm as auto

    return auto(*args, **kwargs)
