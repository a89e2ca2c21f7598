"""Regenerate the parts of the docs derived from the claims registry.

    python docs/regenerate.py          # write docs/certificate.schema.json and the claims table
    python docs/regenerate.py --check  # exit 1 if either differs from the registry (the tests do this)
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from nmpnn_design.certificate import certificate_schema
from nmpnn_design.claims import claims_table

DOCS = Path(__file__).resolve().parent
SCHEMA_FILE = DOCS / "certificate.schema.json"
TABLE_FILE = DOCS / "certificate.md"
_BLOCK = re.compile(r"(<!-- claims-table:start[^\n]*-->\n).*?(<!-- claims-table:end -->)", re.S)


def expected() -> dict:
    """``{path: text}`` of every generated file as the registry says it should be."""
    table = TABLE_FILE.read_text(encoding="utf-8")
    if not _BLOCK.search(table):
        raise SystemExit(f"{TABLE_FILE} has no claims-table markers")
    return {SCHEMA_FILE: json.dumps(certificate_schema(), indent=1, ensure_ascii=False) + "\n",
            TABLE_FILE: _BLOCK.sub(lambda m: m.group(1) + claims_table() + m.group(2), table)}


def main(argv) -> int:
    stale = [path for path, text in expected().items()
             if not path.exists() or path.read_text(encoding="utf-8") != text]
    if "--check" in argv:
        for path in stale:
            print(f"{path} is out of date: run python docs/regenerate.py", file=sys.stderr)
        return 1 if stale else 0
    for path, text in expected().items():
        path.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
