"""Write the app's OpenAPI document: `python -m service.export_openapi openapi/openapi.json`."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from service.main import create_app
from service.settings import Settings


def document() -> dict[str, Any]:
    """The schema of an app with default settings (independent of the environment)."""
    return create_app(Settings(_env_file=None, api_keys=())).openapi()  # type: ignore[call-arg]


def render(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    target = Path(args[0]) if args else Path("openapi/openapi.json")
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(render(document()), encoding="utf-8")
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
