"""One-off experiments whose figures a note or a model card quotes; each says what it measured."""

import json
import sys
from pathlib import Path


def write_record(path: Path, record: dict) -> None:
    """An experiment's record, where `python -m tools results` reads it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {path}", file=sys.stderr)
