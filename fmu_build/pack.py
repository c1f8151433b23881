"""The ``.fmu`` archive: description, binaries, sources and documentation in one zip."""
from __future__ import annotations

import zipfile
from pathlib import Path

from .schema import Model

PLATFORM = "linux64"
#: FMI 2.0 platform folder -> the binary's file extension (FMI 2.0.x section 2.3).
PLATFORMS = {"linux64": ".so", "win64": ".dll"}


def pack(part: Path, model: Model, model_description: str, libs: dict[str, Path], sources: dict[str, Path],
         documentation: str, platform_folders: dict[str, str] | None = None) -> None:
    """Write the archive to ``part`` (renamed into place once validated); ``libs`` maps a
    platform (``linux64``, ``win64``) to its binary, stored under ``binaries/<folder>/``
    with the folder its FMI 2.0 name unless ``platform_folders`` renames it (FMI 3.0's
    platform tuples, ``x86_64-linux``)."""
    folders = platform_folders or {}
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", model_description)
        for platform in PLATFORMS:
            if platform in libs:
                z.write(libs[platform], f"binaries/{folders.get(platform, platform)}/{model.name}{PLATFORMS[platform]}")
        for name, p in sources.items():
            z.write(p, f"sources/{name}")
        z.writestr("documentation/index.html", documentation)
        z.write(model.folder / "model.toml", "documentation/model.toml")
