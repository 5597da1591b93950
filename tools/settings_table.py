"""Write docs/settings.md and the keyframe file's JSON Schema from the settings' one definition (keytween.settings);
with --check, only say whether the committed files are current (exit 1 when not).

    python tools/settings_table.py [--check]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from keytween.settings.keyframes import file_schema_text
from keytween.settings.table import settings_markdown

ROOT = Path(__file__).resolve().parents[1]
GENERATED = {
    ROOT / "docs" / "settings.md": settings_markdown,
    ROOT / "src" / "keytween" / "schemas" / "keyframes.schema.json": file_schema_text,
}


def main() -> int:
    """Write (or check) every generated file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check that the files are current")
    args = parser.parse_args()
    stale = []
    for path, make in GENERATED.items():
        text = make()
        if args.check:
            if not path.is_file() or path.read_text() != text:
                stale.append(path)
        else:
            path.write_text(text)
            print(f"wrote {path.relative_to(ROOT)}")
    for path in stale:
        print(f"{path.relative_to(ROOT)} is not current: run python tools/settings_table.py", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
