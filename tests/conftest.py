"""What the test files share: the repository's ``scripts/`` imported as modules."""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

SCRIPTS_DIR = Path(__file__).resolve().parent.parent / "scripts"


def import_script(name: str) -> ModuleType:
    """Import one of ``scripts/`` (e.g. ``"train"``) as a module, to call its ``main(argv)``."""
    sys.path.insert(0, str(SCRIPTS_DIR))
    try:
        return __import__(name)
    finally:
        sys.path.pop(0)
