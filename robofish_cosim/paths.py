"""Where the project's files are, and the built FMUs."""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"
SCENARIO_DIR = ROOT / "scenarios"


def fmu_path(model: str, sanitize: bool = False) -> Path:
    """Path of the built `model` FMU (NCPG or Pike), built first if it is missing or stale."""
    out = FMU_DIR / "sanitize" if sanitize else FMU_DIR
    path = out / f"{model}.fmu"
    src = ROOT / "fmu_src"
    newest = max(p.stat().st_mtime for p in src.rglob("*") if p.is_file())
    if not path.exists() or path.stat().st_mtime < newest:
        import build_fmus
        folders = {build_fmus.load_model(f).name: f for f in build_fmus.model_folders()}
        if model not in folders:
            raise FileNotFoundError(f"no model '{model}' under {src}: expected one of {sorted(folders)}")
        build_fmus.build_model(folders[model], out, sanitize=sanitize)
    return path
