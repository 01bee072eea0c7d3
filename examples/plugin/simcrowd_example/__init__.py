"""An example simcrowd plugin: the planner ``yield-right`` and the predictor ``damped-cv``.

Installed (``pip install -e examples/plugin``), both are found by name wherever simcrowd takes a
planner or predictor name; entry points in this package's ``pyproject.toml`` say where they are.
Importing the package is cheap (numpy only), as an entry point's module should be.
"""

from simcrowd_example.planner import YieldRight
from simcrowd_example.predictor import DampedCV

__all__ = ["DampedCV", "YieldRight"]
