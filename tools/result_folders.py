"""The result folders a table tool reads: those named, or those a sweep folder holds."""

from __future__ import annotations

from pathlib import Path


def result_folders(paths: list[Path]) -> list[Path]:
    """Each result folder named (it holds summary.json), or found one level inside a folder
    named (a sweep's); a folder with neither is refused, naming it."""
    out = []
    for path in paths:
        if (path / "summary.json").is_file():
            out.append(path)
        else:
            found = sorted(p.parent for p in path.glob("*/summary.json"))
            if not found:
                raise SystemExit(f"{path}: no summary.json in it or in its folders")
            out += found
    return out
