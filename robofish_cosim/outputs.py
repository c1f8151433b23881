"""Output files and folders of the `robofish` verbs: written atomically, one run per folder.

- `atomic_path(path)`: a temporary name in the same folder to write to; on success the
  file is flushed to disk (fsync, which is also where a full disk shows up) and renamed
  onto `path` (os.replace); on failure it is removed.  `path` holds its old content or
  the new one, never a part of it.  `write_bytes`, `write_text`, `write_json` and
  `save_figure` are built on it; an OSError names the final file, not the temporary one.
- `StagedFile`: the same in two steps, written now and renamed later (summary.json is
  written before the trace is closed and renamed last).
- `OutputFolder(path, outputs)`: a context that checks `path` is (or can become) a
  folder, creates it, holds an exclusive lock on it (fcntl.flock on `.robofish.lock`
  inside; a second run into the same folder gets `OutputFolderBusy`) and moves whatever
  a previous run left under the names `outputs` into `previous/` (replacing the
  generation before), so that nothing of an earlier run sits beside the new outputs.
  Entering a folder this process already holds does nothing (adapt holds the folder
  around run_scenario).
- Disk space for the end: on entry the folder also gets `.robofish.reserve`, a quarter
  of the free space up to RESERVE_BYTES allocated (posix_fallocate) for as long as the
  folder is held.  When a
  file staged in the folder (summary.json and the other JSON outputs) meets a full disk,
  the reserve is freed and the file written again, so that a run on a full disk can still
  say so in its summary.
- Telling a live run from a dead one: a status "running" (summary.json) is true only
  while a process holds the folder's lock; `holder(folder)` says which one (None: no
  run holds it, so "running" means the run was killed).  `robofish` verbs check it the
  same way before they use a folder.
"""
from __future__ import annotations

import csv
import errno
import fcntl
import io
import json
import os
import secrets
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

from .errors import InputError, OutputFolderBusy

LOCK_NAME = ".robofish.lock"
RESERVE_NAME = ".robofish.reserve"
RESERVE_BYTES = 1024 ** 2
PREVIOUS = "previous"


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def _write_and_sync(f, data: bytes) -> None:
    """Write `data` to the open file `f` and push it to the disk."""
    f.write(data)
    f.flush()
    os.fsync(f.fileno())


def _sync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _named(e: OSError, path: Path) -> OSError:
    """The same error, naming `path` (the file the caller asked for) instead of a temporary name."""
    return OSError(e.errno, e.strerror or str(e), str(path)) if e.errno is not None else e


def _remove(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to `path`; write the file there (module docstring)."""
    path = Path(path)
    tmp = _tmp_name(path)
    try:
        yield tmp
        _sync_path(tmp)
        os.replace(tmp, path)
    except OSError as e:
        _remove(tmp)
        raise _named(e, path) from e
    except BaseException:
        _remove(tmp)
        raise


class StagedFile:
    """`path` written under a temporary name by `stage`, renamed onto `path` by `commit`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.tmp: Path | None = None

    def stage(self, data: bytes) -> None:
        self.discard()
        tmp = _tmp_name(self.path)
        try:
            try:
                with open(tmp, "xb") as f:
                    _write_and_sync(f, data)
            except OSError as e:
                if e.errno != errno.ENOSPC or not release_reserve(self.path):
                    raise
                _remove(tmp)  # written again into the space the folder held back
                with open(tmp, "xb") as f:
                    _write_and_sync(f, data)
        except OSError as e:
            _remove(tmp)
            raise _named(e, self.path) from e
        except BaseException:
            _remove(tmp)
            raise
        self.tmp = tmp

    def commit(self) -> Path:
        if self.tmp is None:
            raise RuntimeError(f"{self.path}: nothing staged")
        try:
            os.replace(self.tmp, self.path)
        except OSError as e:
            self.discard()
            raise _named(e, self.path) from e
        self.tmp = None
        return self.path

    def discard(self) -> None:
        if self.tmp is not None:
            _remove(self.tmp)
            self.tmp = None


def write_bytes(path: str | Path, data: bytes) -> Path:
    staged = StagedFile(path)
    staged.stage(data)
    return staged.commit()


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2) + "\n")


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """A CSV table (a header line, then the rows), written atomically."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return write_text(path, buf.getvalue())


def save_figure(fig, path: str | Path, quick: bool = False, **kwargs) -> Path:
    """`fig.savefig(path, **kwargs)`, atomically (the format from the suffix of `path`).
    `quick`: a PNG asked for with no savefig option but `dpi` is written by `quick_png`."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    with atomic_path(path) as tmp:
        if quick and kwargs["format"] == "png" and set(kwargs) <= {"format", "dpi"}:
            quick_png(fig, tmp, kwargs.get("dpi", fig.dpi))
        else:
            fig.savefig(tmp, **kwargs)
    return path


def quick_png(fig, path: str | Path, dpi: float) -> None:
    """`fig` as a PNG at `dpi`: the pixels `savefig` draws, but in RGB where every pixel is
    opaque (a figure on its white face) and zlib level 1 (savefig: RGBA at level 6).  The
    same image (decoded, each pixel equal) at about half the encoding time of a run's plot
    and a file a few per cent smaller (BENCHMARKS.md, "Short runs")."""
    import io

    import matplotlib
    import numpy as np
    from PIL import Image, PngImagePlugin
    buf = io.BytesIO()
    fig.savefig(buf, format="rgba", dpi=dpi)
    data = np.frombuffer(buf.getbuffer(), np.uint8)
    w_in, h_in = fig.get_size_inches()
    size = next(((w, h) for w in {int(w_in * dpi), round(w_in * dpi)} for h in {int(h_in * dpi), round(h_in * dpi)}
                 if w * h * 4 == data.size), None)
    if size is None:  # (not the size matplotlib draws at: let it write the file)
        fig.savefig(path, format="png", dpi=dpi)
        return
    rgba = data.reshape(size[1], size[0], 4)
    opaque = bool((rgba[..., 3] == 255).all())
    info = PngImagePlugin.PngInfo()
    info.add_text("Software", f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/")
    Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else rgba, "RGB" if opaque else "RGBA").save(
        path, format="png", compress_level=1, dpi=(dpi, dpi), pnginfo=info)


# ---------------------------------------------------------------------- output folders

_HELD: dict[str, "OutputFolder"] = {}


def release_reserve(path: str | Path) -> bool:
    """Free the disk space held back by the output folder (held by this process) that
    `path` is in; True if that freed any."""
    where = os.path.realpath(path)
    for key, folder in _HELD.items():
        if where == key or where.startswith(key + os.sep):
            return folder.release_reserve()
    return False


def holder(folder: str | Path) -> int | None:
    """The pid of the process holding the output folder `folder` (its run is alive), or
    None if none does: a summary.json saying "running" is then a run that died."""
    lock = Path(folder) / LOCK_NAME
    key = os.path.realpath(folder)
    if key in _HELD:
        return os.getpid()
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                text = os.read(fd, 64).decode(errors="replace").strip()
                return int(text) if text.isdigit() else -1
            raise
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _hold_space(path: Path, size: int) -> int:
    """Allocate to the file `path` up to `size` bytes, at most a quarter of the free space
    (halving on a full disk, down to 16 kB); returns the bytes held (0: none, no file)."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
    try:
        st = os.fstatvfs(fd)
        size = min(size, st.f_bavail * st.f_frsize // 4)
        while size >= 16 * 1024:
            try:
                os.posix_fallocate(fd, 0, size)
                return size
            except OSError as e:
                if e.errno != errno.ENOSPC:
                    break  # (a file system without fallocate: no reserve)
                size //= 2
    finally:
        os.close(fd)
    _remove(path)
    return 0


class OutputFolder:
    """The output folder of one run (module docstring).  `flag` names the option the
    folder came from in error messages."""

    def __init__(self, path: str | Path, outputs: Iterable[str] = (), flag: str = "--out"):
        self.path = Path(path)
        self.outputs = tuple(dict.fromkeys(outputs))
        self.flag = flag
        self.moved: list[str] = []
        self._fd: int | None = None
        self._key = ""
        self.reserved = 0  # bytes held back for the end (module docstring)

    @property
    def lock_path(self) -> Path:
        return self.path / LOCK_NAME

    def __enter__(self) -> "OutputFolder":
        self._key = os.path.realpath(self.path)
        if self._key in _HELD:  # this process holds it already
            return self
        where = f"{self.flag} {self.path}"
        if self.path.exists() and not self.path.is_dir():
            raise InputError(f"{where}: expected a folder for the outputs, but it is an existing file")
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise InputError(f"{where}: cannot write into the output folder ({e.strerror})") from e
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            holder = os.read(fd, 64).decode(errors="replace").strip()
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputFolderBusy(f"{where}: the folder is in use by another run"
                                       f"{f' (pid {holder})' if holder else ''}; wait for it to end or choose "
                                       f"another folder") from None
            raise
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError:
            pass  # the pid is only for the message of a refused run
        self._fd = fd
        _HELD[self._key] = self
        try:
            self._move_previous()
            self.reserved = _hold_space(self.path / RESERVE_NAME, RESERVE_BYTES)
        except BaseException:
            self._release()
            raise
        return self

    def release_reserve(self) -> bool:
        """Free the space held back; True if there was any."""
        held, self.reserved = self.reserved, 0
        _remove(self.path / RESERVE_NAME)
        return held > 0

    def _move_previous(self) -> None:
        for name in self.outputs:  # temporary files of a run that was killed
            for stale in self.path.glob(f".{name}.*.tmp"):
                _remove(stale)
        found = [n for n in self.outputs if os.path.lexists(self.path / n)]
        if not found:
            return
        prev = self.path / PREVIOUS
        if not prev.is_dir():
            os.mkdir(prev)
        for name in self.outputs:  # one generation: nothing of the one before stays
            old = prev / name
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old)
            elif os.path.lexists(old):
                os.unlink(old)
        for name in found:
            os.replace(self.path / name, prev / name)
        self.moved = found

    def _release(self) -> None:
        _HELD.pop(self._key, None)
        if self._fd is not None:
            self.release_reserve()
            try:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            self._release()
