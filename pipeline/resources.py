"""Where the project's own small data lives: the checkout's ``datasets/`` folder, or, in an
installed (non-editable) bayeslog, the copy the wheel puts in ``<prefix>/share/bayeslog/datasets``."""

from __future__ import annotations

import sys
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parents[1] / "datasets"
_INSTALLED = Path(sys.prefix) / "share" / "bayeslog" / "datasets"


def datasets_dir() -> Path:
    """The folder with manifest.toml, office.yaml|pgm and batch.mk."""
    return _CHECKOUT if (_CHECKOUT / "manifest.toml").exists() else _INSTALLED
