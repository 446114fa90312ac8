"""Test-wide setup: tests/shared_data.py importable from every test folder (``from shared_data import ...``)."""

import sys
from pathlib import Path

# pytest's default (prepend) import mode puts this folder on sys.path already; inserting it here keeps the helper
# importable under --import-mode=importlib too, which adds no test folder to sys.path.
_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
